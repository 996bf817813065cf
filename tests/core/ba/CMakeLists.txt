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
endif()
# The CUDA kernel's per-pixel arithmetic run on the host against the ATen assembly (every build).
d3flow_add_test(NAME core/ba/ba_assembly_emulation_test TORCH SOURCES ba_assembly_emulation_test.cc DEPS d3flow_ba
                TIMEOUT 120)
