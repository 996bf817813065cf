# core/ba: the dense bundle-adjustment (DBA) layer -- Gauss-Newton over SE3 poses and inverse depths with the
# Schur complement of the per-pixel depth block in DROID's sparse per-edge layout, written in batched torch ops
# (CPU/CUDA, differentiable), plus CUDA kernels for inference (cuda/, only with D3FLOW_WITH_CUDA): the assembly and
# the no-grad pose update, and the SLAM's induced coordinates (induced_coords.h, used by core/slam's factor graph);
# the SLAM's DBA steps as CUDA graphs (step_graphs.h; the graphs only with D3FLOW_WITH_CUDA, eager otherwise).
d3flow_add_library(NAME d3flow_ba TORCH SOURCES dba.cc ba_assembly.cc fused_step.cc induced_coords.cc step_graphs.cc
    DEPS d3flow_ops d3flow_geometry d3flow_common
    CUDA_SOURCES cuda/ba_assembly_kernel.cu cuda/ba_retract_kernel.cu cuda/ba_assembly_cuda.cc
                 cuda/induced_coords_kernel.cu cuda/induced_coords_cuda.cc cuda/step_graphs_cuda.cc
                 cuda/ba_fused_kernel.cu cuda/ba_fused_cuda.cc)
if(D3FLOW_WITH_CUDA)
  # The torch PCH is a C++ one; nvcc compiles the torch-free kernel file on its own.
  set_source_files_properties(cuda/ba_assembly_kernel.cu cuda/ba_retract_kernel.cu cuda/induced_coords_kernel.cu
                              cuda/ba_fused_kernel.cu
                              PROPERTIES SKIP_PRECOMPILE_HEADERS ON)
  # No multiply-add contraction in the induced coordinates: they reproduce geo::ProjectiveTransform's rounding (ATen
  # runs every product and sum as its own op); the kernel is bound by memory, so FMA would buy nothing.
  set_source_files_properties(cuda/induced_coords_kernel.cu PROPERTIES COMPILE_OPTIONS "--fmad=false")
endif()
