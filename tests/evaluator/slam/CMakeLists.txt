# SLAM end-to-end tests on synthetic scenes (oracle operator), bad input, and the report writers.
if(TARGET d3flow_evaluator_slam)
  d3flow_add_test(NAME evaluator/slam_oracle_test TORCH SOURCES slam_oracle_test.cc DEPS d3flow_evaluator_slam TIMEOUT 300)
  d3flow_add_test(NAME evaluator/slam_bad_input_test TORCH SOURCES slam_bad_input_test.cc DEPS d3flow_evaluator_slam TIMEOUT 300)
  d3flow_add_test(NAME evaluator/slam_outputs_test TORCH SOURCES slam_outputs_test.cc DEPS d3flow_evaluator_slam TIMEOUT 300)
  # The oracle SLAM on CUDA against the CPU run (the no-grad DBA kernels end to end; built everywhere, skipped
  # without a GPU; run with `ctest -L cuda`).
  d3flow_add_test(NAME evaluator/slam_cuda_test TORCH SOURCES slam_cuda_test.cc DEPS d3flow_evaluator_slam
                  TIMEOUT 300 LABELS cuda)
  # SlamOptions::amp: the network operator under autocast against fp32 (random weights) and the SLAM end to end with
  # the bundled weights: bf16 on the CPU; fp16 and bf16 on a GPU (label cuda, skipped without one).
  d3flow_add_test(NAME evaluator/slam_amp_test TORCH SOURCES slam_amp_test.cc DEPS d3flow_evaluator_slam TIMEOUT 120)
  d3flow_add_test(NAME evaluator/slam_amp_cuda_test TORCH SOURCES slam_amp_test.cc DEPS d3flow_evaluator_slam
                  TIMEOUT 300 DEFINES D3FLOW_TEST_CUDA=1 LABELS cuda)
  # SlamOptions::cuda_graphs: the SLAM with the bundled weights, graphs on vs off on a GPU (label cuda, skipped
  # without one or without CUDA in the build).
  d3flow_add_test(NAME evaluator/slam_graphs_cuda_test TORCH SOURCES slam_graphs_cuda_test.cc
                  DEPS d3flow_evaluator_slam TIMEOUT 300 LABELS cuda)
  # SlamOptions::cudnn_benchmark: cuDNN's autotuner on vs off end to end on a GPU (label cuda, skipped without one;
  # its CPU refusal case runs everywhere).
  d3flow_add_test(NAME evaluator/slam_cudnn_cuda_test TORCH SOURCES slam_cudnn_cuda_test.cc
                  DEPS d3flow_evaluator_slam TIMEOUT 300 LABELS cuda)
  # SlamOptions::corr_half: the correlation lookup on float16 feature levels against float32, end to end, on the
  # CPU and (label cuda, skipped without one) on a GPU.
  d3flow_add_test(NAME evaluator/slam_corr_half_test TORCH SOURCES slam_corr_half_test.cc DEPS d3flow_evaluator_slam
                  TIMEOUT 300)
  d3flow_add_test(NAME evaluator/slam_corr_half_cuda_test TORCH SOURCES slam_corr_half_test.cc
                  DEPS d3flow_evaluator_slam TIMEOUT 300 DEFINES D3FLOW_TEST_CUDA=1 LABELS cuda)
  # SlamOptions::net_dtype / channels_last: the network converted once to a 16-bit dtype against float32, end to
  # end, on the CPU (bfloat16) and (label cuda, skipped without one) on a GPU (float16 channels-last, bfloat16).
  d3flow_add_test(NAME evaluator/slam_net_dtype_test TORCH SOURCES slam_net_dtype_test.cc DEPS d3flow_evaluator_slam
                  TIMEOUT 300)
  d3flow_add_test(NAME evaluator/slam_net_dtype_cuda_test TORCH SOURCES slam_net_dtype_test.cc
                  DEPS d3flow_evaluator_slam TIMEOUT 300 DEFINES D3FLOW_TEST_CUDA=1 LABELS cuda)
  # SlamOptions::frontend_corr: the frontend's stored per-edge correlation volumes ("volume", and "hybrid"'s levels
  # 1..3 with level 0 on the fly) against the on-the-fly lookup, end to end (mono and stereo), on the CPU and (label
  # cuda, skipped without one) on a GPU.
  d3flow_add_test(NAME evaluator/slam_frontend_corr_test TORCH SOURCES slam_frontend_corr_test.cc
                  DEPS d3flow_evaluator_slam TIMEOUT 300)
  d3flow_add_test(NAME evaluator/slam_frontend_corr_cuda_test TORCH SOURCES slam_frontend_corr_test.cc
                  DEPS d3flow_evaluator_slam TIMEOUT 300 DEFINES D3FLOW_TEST_CUDA=1 LABELS cuda)
  # SlamOptions::encoder_graphs: the option, its Validate refusal and the --encoder-graphs flag on the CPU; replayed
  # encoder / motion-filter outputs against eager ones and the SLAM on vs off on a GPU (label cuda, skipped without
  # one or without CUDA in the build).
  d3flow_add_test(NAME evaluator/slam_encoder_graphs_test TORCH SOURCES slam_encoder_graphs_test.cc
                  DEPS d3flow_evaluator_slam CLI11::CLI11 TIMEOUT 120)
  d3flow_add_test(NAME evaluator/slam_encoder_graphs_cuda_test TORCH SOURCES slam_encoder_graphs_test.cc
                  DEPS d3flow_evaluator_slam CLI11::CLI11 TIMEOUT 300 DEFINES D3FLOW_TEST_CUDA=1 LABELS cuda)
  # SlamOptions::dba_fused: the DBA's fused step against the default ATen step, end to end (mono), on the CPU and
  # (label cuda, skipped without one) on a GPU.
  d3flow_add_test(NAME evaluator/slam_dba_fused_test TORCH SOURCES slam_dba_fused_test.cc
                  DEPS d3flow_evaluator_slam TIMEOUT 300)
  d3flow_add_test(NAME evaluator/slam_dba_fused_cuda_test TORCH SOURCES slam_dba_fused_test.cc
                  DEPS d3flow_evaluator_slam TIMEOUT 300 DEFINES D3FLOW_TEST_CUDA=1 LABELS cuda)
endif()
# --device cuda without a GPU, malformed devices, weights of the wrong variant (issue 17).
if(TARGET d3flow_evaluator_slam AND TARGET d3flow_net)
  d3flow_add_test(NAME evaluator/device_variant_test TORCH SOURCES device_variant_test.cc
                  DEPS d3flow_evaluator_slam d3flow_net TIMEOUT 120)
endif()
