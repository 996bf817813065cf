# trainer: the training controller (self-supervised D3FlowSLAM), data-parallel c10d collectives, checkpoints.
# c10d's ProcessGroupGloo needs gloo's headers (Debian: libgloo-dev; PyTorch wheels ship none), and
# ProcessGroupNCCL needs a CUDA LibTorch + nccl.h: both are detected here and only trainer/distributed.cc sees
# the resulting D3FLOW_HAVE_C10D_GLOO / D3FLOW_HAVE_C10D_NCCL.
if(NOT TARGET d3flow_losses OR NOT TARGET d3flow_dataloader OR NOT TARGET d3flow_ops)
  message(STATUS "trainer: skipped (needs d3flow_losses, d3flow_dataloader and d3flow_ops)")
  return()
endif()

# Header presence only (a try-compile of c10d headers costs minutes on a loaded 2-core machine).
find_path(D3FLOW_C10D_GLOO_HEADER torch/csrc/distributed/c10d/ProcessGroupGloo.hpp HINTS ${TORCH_INCLUDE_DIRS})
find_path(D3FLOW_GLOO_INCLUDE_DIR gloo/config.h HINTS ${TORCH_INCLUDE_DIRS} /usr/include /usr/local/include)
if(D3FLOW_C10D_GLOO_HEADER AND D3FLOW_GLOO_INCLUDE_DIR)
  set(D3FLOW_HAVE_C10D_GLOO ON CACHE INTERNAL "c10d Gloo usable (tests/trainer reads it)" FORCE)
else()
  set(D3FLOW_HAVE_C10D_GLOO OFF CACHE INTERNAL "c10d Gloo usable (tests/trainer reads it)" FORCE)
endif()

set(_nccl OFF)
if(D3FLOW_WITH_CUDA)
  find_path(D3FLOW_NCCL_INCLUDE_DIR nccl.h
            HINTS $ENV{NCCL_HOME}/include ${CUDAToolkit_INCLUDE_DIRS} ${TORCH_INSTALL_PREFIX}/../nvidia/nccl/include
                  ${TORCH_INSTALL_PREFIX}/../../nvidia/nccl/include /usr/include /usr/local/cuda/include)
  if(D3FLOW_NCCL_INCLUDE_DIR)
    set(_nccl ON)
  endif()
endif()
message(STATUS "trainer: c10d Gloo=${D3FLOW_HAVE_C10D_GLOO} NCCL=${_nccl}")

set(_tr_deps d3flow_losses d3flow_ops d3flow_geometry d3flow_dataloader d3flow_common)
if(TARGET d3flow_net)
  list(APPEND _tr_deps d3flow_net)
endif()
d3flow_add_library(NAME d3flow_trainer TORCH
    SOURCES amp.cc distributed.cc checkpoint.cc data.cc model.cc trainer.cc overfit.cc mask_iou.cc
    DEPS ${_tr_deps})
if(TARGET d3flow_net)
  target_compile_definitions(d3flow_trainer PRIVATE D3FLOW_TRAINER_HAS_NET=1)
endif()
if(D3FLOW_HAVE_C10D_GLOO)
  set_property(SOURCE distributed.cc APPEND PROPERTY COMPILE_DEFINITIONS D3FLOW_HAVE_C10D_GLOO=1)
  if(NOT D3FLOW_GLOO_INCLUDE_DIR STREQUAL "/usr/include")  # -I/usr/include breaks libstdc++'s include_next
    set_property(SOURCE distributed.cc APPEND PROPERTY INCLUDE_DIRECTORIES ${D3FLOW_GLOO_INCLUDE_DIR})
  endif()
endif()
if(_nccl)
  set_property(SOURCE distributed.cc APPEND PROPERTY COMPILE_DEFINITIONS D3FLOW_HAVE_C10D_NCCL=1)
  if(NOT D3FLOW_NCCL_INCLUDE_DIR STREQUAL "/usr/include")
    set_property(SOURCE distributed.cc APPEND PROPERTY INCLUDE_DIRECTORIES ${D3FLOW_NCCL_INCLUDE_DIR})
  endif()
endif()
# distributed.cc does not use the PCH: its c10d headers need USE_C10D_* defined before any torch header.
set_source_files_properties(distributed.cc PROPERTIES SKIP_PRECOMPILE_HEADERS ON)
