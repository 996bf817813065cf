# cli: the `d3flow` binary. Each subcommand lives in cmd_<name>.cc and registers itself in commands.h.
file(GLOB _cmd_sources ${CMAKE_CURRENT_SOURCE_DIR}/cmd_*.cc)
add_executable(d3flow main.cc ${_cmd_sources})
target_include_directories(d3flow PRIVATE ${PROJECT_SOURCE_DIR} ${CMAKE_BINARY_DIR}/generated)
target_compile_options(d3flow PRIVATE ${D3FLOW_WARNINGS})
target_link_libraries(d3flow PRIVATE CLI11::CLI11 d3flow_common ${TORCH_LIBRARIES})
d3flow_reuse_pch_in_executable(d3flow)
# Optional parts link in when their libraries exist (each guarded by its own TARGET check).
foreach(_lib d3flow_geometry d3flow_align d3flow_evaluator d3flow_dataloader d3flow_net d3flow_ba d3flow_trainer
        d3flow_slam d3flow_server)
  if(TARGET ${_lib})
    target_link_libraries(d3flow PRIVATE ${_lib})
    string(TOUPPER ${_lib} _up)
    target_compile_definitions(d3flow PRIVATE ${_up}_AVAILABLE=1)
  endif()
endforeach()
set_target_properties(d3flow PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
