d3flow_add_test(NAME core/ba/dba_test TORCH SOURCES dba_test.cc DEPS d3flow_ba TIMEOUT 120)
# The sparse per-edge Schur solve against the dense-E reference (values and gradients).
d3flow_add_test(NAME core/ba/dba_sparse_test TORCH SOURCES dba_sparse_test.cc DEPS d3flow_ba TIMEOUT 120)
# CUDA kernel assembly == ATen assembly, CUDA step == CPU step (float32/float64). Built only with the kernel;
# run on the GPU machine with `ctest -L cuda` (no skips).
if(D3FLOW_WITH_CUDA)
  d3flow_add_test(NAME core/ba/dba_cuda_test TORCH SOURCES dba_cuda_test.cc DEPS d3flow_ba LABELS cuda TIMEOUT 300)
  # The first CUDA solves of a process from 8 threads at once (its own process: nothing loaded before).
  d3flow_add_test(NAME core/ba/dba_cuda_threads_test TORCH SOURCES dba_cuda_threads_test.cc DEPS d3flow_ba
                  LABELS cuda TIMEOUT 120)
  # The no-grad step on CUDA (issue 18): pose-update kernel, planned step vs the CPU differentiable step, ops per step.
  d3flow_add_test(NAME core/ba/dba_fast_cuda_test TORCH SOURCES dba_fast_cuda_test.cc DEPS d3flow_ba LABELS cuda
                  TIMEOUT 300)
endif()
# The CUDA kernel's per-pixel arithmetic run on the host against the ATen assembly (every build).
d3flow_add_test(NAME core/ba/ba_assembly_emulation_test TORCH SOURCES ba_assembly_emulation_test.cc DEPS d3flow_ba
                TIMEOUT 120)
# Dispatcher ops of one DBA step per part (printed) with an upper bound on the no-grad path (issue 18).
d3flow_add_test(NAME core/ba/dba_ops_test TORCH SOURCES dba_ops_test.cc DEPS d3flow_ba TIMEOUT 120)
# The no-grad step (StepPlan, fused pose update) against the differentiable step, and the pose update's arithmetic
# (core/ba/cuda/se3_retract.cuh) against geo::Retr (every build).
d3flow_add_test(NAME core/ba/dba_fast_test TORCH SOURCES dba_fast_test.cc DEPS d3flow_ba TIMEOUT 120)
# The fused no-grad step (ba::Options::fused_step): the host loops over the kernels' functions against FastStep, and
# its ops per step (every build).
d3flow_add_test(NAME core/ba/dba_fused_test TORCH SOURCES dba_fused_test.cc DEPS d3flow_ba TIMEOUT 120)
# The fused step's CUDA kernels against FastStep on the GPU (built everywhere, skipped without a GPU; `ctest -L cuda`).
d3flow_add_test(NAME core/ba/dba_fused_cuda_test TORCH SOURCES dba_fused_cuda_test.cc DEPS d3flow_ba LABELS cuda
                TIMEOUT 300)
# The fused induced coordinates of the SLAM (issue 18): the kernel's arithmetic on the host against
# geo::ProjectiveTransform and the argument checks (every build); the kernel on the GPU against the ATen path on the
# same CUDA tensors and against the CPU (built everywhere, skipped without a GPU; `ctest -L cuda`).
d3flow_add_test(NAME core/ba/induced_coords_test TORCH SOURCES induced_coords_test.cc DEPS d3flow_ba TIMEOUT 120)
d3flow_add_test(NAME core/ba/induced_coords_cuda_test TORCH SOURCES induced_coords_cuda_test.cc DEPS d3flow_ba
                LABELS cuda TIMEOUT 120)
# `d3flow bench-dba` (FastStep vs the fused step; its table and usage errors) run as a user runs it, on the CPU.
if(TARGET d3flow)
  d3flow_add_test(NAME core/ba/bench_dba_cli_test SOURCES bench_dba_cli_test.cc TIMEOUT 120
                  DEFINES D3FLOW_BIN="$<TARGET_FILE:d3flow>")
  add_dependencies(core_ba_bench_dba_cli_test d3flow)
endif()
