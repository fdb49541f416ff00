# coopmanip-core: C++ mirror of coopmanip's per-arm terms and plant, on the Pinocchio
# that the `pin` wheel ships (cmeel prefix), with nanobind bindings.
#
# Facts this file relies on (measured in the feasibility trial; core/README.md, "Build"):
#  * libpinocchio_default.so holds explicit instantiations for double / VectorXd
#    arguments; calls with those exact types link to it instead of compiling the
#    algorithm here (PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION comes with the target).
#  * the library is built for baseline x86-64: never add -march=native (Eigen's
#    alignment, hence Pinocchio's structure layouts, would change silently).
#  * the library has no version in its name: the `pin` version is recorded here and
#    checked at import.
cmake_minimum_required(VERSION 3.18...3.31)
project(coopmanip_core LANGUAGES CXX)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "" FORCE)
endif()
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
set(CMAKE_CXX_VISIBILITY_PRESET hidden)
set(CMAKE_VISIBILITY_INLINES_HIDDEN ON)
# -O2, no -march: the same baseline ISA as the wheel.
set(CMAKE_CXX_FLAGS_RELEASE "-O2 -DNDEBUG")

# Two compiler processes at most (2 cores; the largest translation unit peaks at a
# few GB), whatever -j the build frontend passes.
set_property(GLOBAL PROPERTY JOB_POOLS coopmanip_compile=2 coopmanip_link=1)
set(CMAKE_JOB_POOL_COMPILE coopmanip_compile)
set(CMAKE_JOB_POOL_LINK coopmanip_link)

find_package(Python 3.11 REQUIRED COMPONENTS Interpreter Development.Module)

# --- the pin wheel's cmeel prefix, and the version it holds -----------------------
execute_process(
  COMMAND "${Python_EXECUTABLE}" -c
          "import os, cmeel; print(os.path.join(os.path.dirname(cmeel.__path__[0]), 'cmeel.prefix'), end='')"
  OUTPUT_VARIABLE CMEEL_PREFIX
  RESULT_VARIABLE _rc)
if(NOT _rc EQUAL 0 OR NOT IS_DIRECTORY "${CMEEL_PREFIX}")
  message(FATAL_ERROR "coopmanip-core: no cmeel prefix found from ${Python_EXECUTABLE}; "
                      "install `pin` and build with --no-build-isolation")
endif()
execute_process(
  COMMAND "${Python_EXECUTABLE}" -c "import pinocchio; print(pinocchio.__version__, end='')"
  OUTPUT_VARIABLE PIN_VERSION
  RESULT_VARIABLE _rc)
if(NOT _rc EQUAL 0 OR PIN_VERSION STREQUAL "")
  message(FATAL_ERROR "coopmanip-core: `import pinocchio` failed with ${Python_EXECUTABLE}")
endif()
message(STATUS "coopmanip-core: building against pin ${PIN_VERSION} in ${CMEEL_PREFIX}")

list(PREPEND CMAKE_PREFIX_PATH "${CMEEL_PREFIX}")
set(Boost_NO_WARN_NEW_VERSIONS ON) # cmake 3.25's FindBoost predates the wheel's Boost 1.90
find_package(pinocchio ${PIN_VERSION} EXACT CONFIG REQUIRED NO_DEFAULT_PATH PATHS "${CMEEL_PREFIX}")
get_target_property(_pin_lib pinocchio::pinocchio_default IMPORTED_LOCATION_RELEASE)
message(STATUS "coopmanip-core: linking ${_pin_lib}")

execute_process(
  COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
  OUTPUT_STRIP_TRAILING_WHITESPACE OUTPUT_VARIABLE nanobind_ROOT)
find_package(nanobind CONFIG REQUIRED)

# --- the C++ library (static, linked into the extension) -------------------------
add_library(coopmanip_cpp STATIC
  src/arm.cpp
  src/plant.cpp
  src/blockwise.cpp
  src/integrate.cpp
  src/disturbances.cpp
  src/serialization.cpp) # Boost.Serialization (loadFromString) alone in its own unit
target_include_directories(coopmanip_cpp PUBLIC "${CMAKE_CURRENT_SOURCE_DIR}/include")
target_link_libraries(coopmanip_cpp PUBLIC pinocchio::pinocchio_default)
# RigidConstraintModel is flagged "unsupported" (deprecated) by Pinocchio 4.1 itself.
target_compile_options(coopmanip_cpp PRIVATE -Wall -Wextra -Wno-unused-parameter -Wno-deprecated-declarations)

# --- Python extension -------------------------------------------------------------
nanobind_add_module(_core NOMINSIZE NB_STATIC src/bindings.cpp)
target_link_libraries(_core PRIVATE coopmanip_cpp)
target_compile_options(_core PRIVATE -Wno-deprecated-declarations)
# Import before or after `pinocchio`: find the wheel's library next door in site-packages.
file(RELATIVE_PATH _rel "${Python_SITEARCH}/coopmanip_core" "${CMEEL_PREFIX}/lib")
set_target_properties(_core PROPERTIES INSTALL_RPATH "$ORIGIN/${_rel};${CMEEL_PREFIX}/lib")

configure_file(src/_build_info.py.in "${CMAKE_CURRENT_BINARY_DIR}/_build_info.py" @ONLY)
install(TARGETS _core LIBRARY DESTINATION .)
install(FILES "${CMAKE_CURRENT_BINARY_DIR}/_build_info.py" DESTINATION .)

# The agent control laws (module _laws): their own translation units and library.
include(laws.cmake)

# The whole sampled-data loop (module _loop): its own translation unit and library.
include(loop.cmake)

# Agent bundles (loadAgentBundle, in the laws library) and the real-time example program.
include(realtime.cmake)
