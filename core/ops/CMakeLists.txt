# core/ops: custom torch ops (correlation pyramid lookup, on-the-fly "alt" correlation) in torchvision's layout:
# schema + dispatch wrappers in correlation.cc, one kernel file per backend, the autograd kernel in autograd/.
# The library is SHARED: every object file's static TORCH_LIBRARY registration runs when it is loaded, and the
# users reference ops::EnsureOpsRegistered() (or any wrapper) so --as-needed never drops it. amp.cc: the autocast
# guards of the trainer and the SLAM's network (the one user of ATen's autocast API).
d3flow_add_library(NAME d3flow_ops TORCH
    SOURCES correlation.cc corr_pyramid.cc cpu/correlation_kernel.cc autograd/correlation_autograd.cc device_memory.cc
            amp.cc
    CUDA_SOURCES cuda/correlation_kernel.cu
    DEPS d3flow_common)
if(D3FLOW_WITH_CUDA)
  # The torch PCH is a C++ one; nvcc compiles the kernel file on its own.
  set_source_files_properties(cuda/correlation_kernel.cu PROPERTIES SKIP_PRECOMPILE_HEADERS ON)
endif()
