# The four agent control laws (C++ mirror of coopmanip/control/) and their bindings,
# module coopmanip_core._laws. Included at the end of CMakeLists.txt (it uses the
# targets and variables defined there: coopmanip_cpp, nanobind, _rel).
#
# One translation unit per law, the shared pieces (observer, tables, conventions) in
# common.cpp; none of them includes Boost.Serialization or the constraint solvers.
add_library(coopmanip_laws STATIC
  src/control/common.cpp
  src/control/regressor.cpp
  src/control/adaptive.cpp
  src/control/ppc.cpp
  src/control/computed_torque.cpp
  src/control/gravity.cpp)
target_link_libraries(coopmanip_laws PUBLIC coopmanip_cpp)
target_compile_options(coopmanip_laws PRIVATE -Wall -Wextra -Wno-unused-parameter)

nanobind_add_module(_laws NOMINSIZE NB_STATIC src/control/bindings.cpp)
# dlsym (RTLD_DEFAULT) finds the counting malloc of the allocation test, when preloaded.
target_link_libraries(_laws PRIVATE coopmanip_laws ${CMAKE_DL_LIBS})
set_target_properties(_laws PROPERTIES INSTALL_RPATH "$ORIGIN/${_rel};${CMEEL_PREFIX}/lib")
install(TARGETS _laws LIBRARY DESTINATION .)
