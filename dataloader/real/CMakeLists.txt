# dataloader/real: readers of the real datasets (TUM RGB-D, EuRoC, KITTI odometry, Virtual KITTI 2) and the
# "dino" prior-mask provider (torch, core/dino). Added by dataloader/CMakeLists.txt (add_subdirectory(real)) or,
# before that line exists, through -DD3FLOW_LAYERS="dataloader;dataloader/real;...".
if(NOT TARGET d3flow_dataloader)
  return()
endif()
# When real_readers.cc has been moved into d3flow_dataloader (so ReadSequence can dispatch to it without a
# dependency cycle), d3flow_dataloader_real is only an alias for it.
get_target_property(_dl_srcs d3flow_dataloader SOURCES)
if("real/real_readers.cc" IN_LIST _dl_srcs)
  add_library(d3flow_dataloader_real INTERFACE)
  target_link_libraries(d3flow_dataloader_real INTERFACE d3flow_dataloader)
endif()
if(TARGET d3flow_dino)
  d3flow_add_library(NAME d3flow_dino_prior TORCH SOURCES dino_prior.cc DEPS d3flow_dataloader d3flow_dino)
endif()
