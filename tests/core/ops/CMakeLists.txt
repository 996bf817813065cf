d3flow_add_test(NAME core/ops/correlation_test TORCH SOURCES correlation_test.cc DEPS d3flow_ops TIMEOUT 120)
# CPU <-> CUDA parity (skipped without a GPU; run with `ctest -L cuda`).
d3flow_add_test(NAME core/ops/correlation_cuda_test TORCH SOURCES correlation_cuda_test.cc DEPS d3flow_ops
                LABELS cuda TIMEOUT 120)
# Memory probes: the CPU part everywhere (not labelled cuda, so CI runs it); the CUDA part where a GPU is visible.
d3flow_add_test(NAME core/ops/device_memory_test TORCH SOURCES device_memory_test.cc DEPS d3flow_ops TIMEOUT 60)
# The autocast guards and the inference precision names (core/ops/amp.h; CPU autocast, bf16).
d3flow_add_test(NAME core/ops/amp_test TORCH SOURCES amp_test.cc DEPS d3flow_ops TIMEOUT 60)
