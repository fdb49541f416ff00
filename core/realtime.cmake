# Agent bundles and the real-time example (C++ without Python). Included at the end of
# CMakeLists.txt, after laws.cmake (it uses the target coopmanip_laws, and CMEEL_PREFIX and
# _rel from CMakeLists.txt).
#
# * src/agent_bundle.cpp (include/coopmanip/agent_bundle.hpp): loadAgentBundle, the reader
#   of the directories coopmanip_core.export_agent_bundle writes; added to the laws
#   library so that anything linking coopmanip_laws has it.
# * examples/realtime_agent.cpp: an executable linked to the laws library, installed with
#   the Python package as coopmanip_core/bin/realtime_agent
#   (coopmanip_core.example_program("realtime_agent")).
target_sources(coopmanip_laws PRIVATE src/agent_bundle.cpp)

add_executable(realtime_agent examples/realtime_agent.cpp)
target_link_libraries(realtime_agent PRIVATE coopmanip_laws)
target_compile_options(realtime_agent PRIVATE -Wall -Wextra -Wno-unused-parameter)
# Resolve every dynamic symbol at load time, not on the first call (a real-time loop must
# not pay the lazy binding of libpinocchio_default.so inside its first step).
target_link_options(realtime_agent PRIVATE "LINKER:-z,now")
# libpinocchio_default.so at run time: the wheel's cmeel prefix, relative to
# <site-packages>/coopmanip_core/bin first, then the absolute prefix of the build
# (as the extension modules do).
set_target_properties(realtime_agent PROPERTIES INSTALL_RPATH "$ORIGIN/../${_rel};${CMEEL_PREFIX}/lib")
install(TARGETS realtime_agent RUNTIME DESTINATION bin)
