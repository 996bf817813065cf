# Tests mirror the source tree; ctest names are "<folder>/<name>_test", GPU tests carry the label "cuda".
file(GLOB_RECURSE _d3flow_test_lists RELATIVE ${CMAKE_CURRENT_SOURCE_DIR} */CMakeLists.txt)
foreach(_l ${_d3flow_test_lists})
  get_filename_component(_d ${_l} DIRECTORY)
  add_subdirectory(${_d})
endforeach()
