# common: errors, logging, progress bars (torch-free by design; a check below keeps it so).
d3flow_add_library(NAME d3flow_common SOURCES error.cc progress.cc log.cc metrics.cc process_metrics.cc dir.cc DEPS Threads::Threads)

# common/ must stay torch-free (it is linked by torch-free tools and kept cheap to compile).
file(GLOB _common_sources ${CMAKE_CURRENT_SOURCE_DIR}/*.h ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
foreach(_f ${_common_sources})
  file(STRINGS ${_f} _torch_inc REGEX "^#include [<\"](torch|ATen|c10)/")
  if(_torch_inc)
    message(FATAL_ERROR "common/ must not include torch: ${_f}")
  endif()
endforeach()
