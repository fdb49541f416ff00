# The agent control laws (C++ mirror of coopmanip/control/) and their bindings,
# module coopmanip_core._laws. Included at the end of CMakeLists.txt (it uses the
# targets and variables defined there: coopmanip_cpp, nanobind, _rel, Python_EXECUTABLE).
#
# A law is declared once, in Python (its LawSchema, src/coopmanip/control/<law>.py):
# core/tools/generate_laws.py writes the laws' parameter structs, output and state
# visitors and their list (law_params.hpp, law_list.hpp) from those declarations, here at
# build time. Every law's .cpp in src/control/ is compiled (one translation unit per law;
# the shared pieces in common.cpp; none includes Boost.Serialization or the solvers).
set(COOPMANIP_GENERATED "${CMAKE_CURRENT_BINARY_DIR}/generated")
set(_laws_headers
  "${COOPMANIP_GENERATED}/coopmanip/control/law_params.hpp"
  "${COOPMANIP_GENERATED}/coopmanip/control/law_list.hpp")
file(GLOB _law_declarations CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/../src/coopmanip/control/*.py")
add_custom_command(
  OUTPUT ${_laws_headers}
  COMMAND "${CMAKE_COMMAND}" -E env "PYTHONPATH=${CMAKE_CURRENT_SOURCE_DIR}/../src"
          "${Python_EXECUTABLE}" "${CMAKE_CURRENT_SOURCE_DIR}/tools/generate_laws.py" "${COOPMANIP_GENERATED}"
  DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/tools/generate_laws.py" ${_law_declarations}
  COMMENT "coopmanip-core: generating the laws' parameters and traits from their Python declarations"
  VERBATIM)
add_custom_target(coopmanip_law_headers DEPENDS ${_laws_headers})

file(GLOB _law_sources CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/src/control/*.cpp")
list(REMOVE_ITEM _law_sources "${CMAKE_CURRENT_SOURCE_DIR}/src/control/bindings.cpp")
add_library(coopmanip_laws STATIC ${_law_sources})
add_dependencies(coopmanip_laws coopmanip_law_headers)
target_include_directories(coopmanip_laws PUBLIC "${COOPMANIP_GENERATED}")
target_link_libraries(coopmanip_laws PUBLIC coopmanip_cpp)
target_compile_options(coopmanip_laws PRIVATE -Wall -Wextra -Wno-unused-parameter)

nanobind_add_module(_laws NOMINSIZE NB_STATIC src/control/bindings.cpp)
add_dependencies(_laws coopmanip_law_headers)
# dlsym (RTLD_DEFAULT) finds the counting malloc of the allocation test, when preloaded.
target_link_libraries(_laws PRIVATE coopmanip_laws ${CMAKE_DL_LIBS})
set_target_properties(_laws PROPERTIES INSTALL_RPATH "$ORIGIN/${_rel};${CMEEL_PREFIX}/lib")
install(TARGETS _laws LIBRARY DESTINATION .)
