# trainer tests. trainer_test: units, label-free, learning, guard and metrics (one binary, several ctest names);
# distributed_test: 2 real Gloo processes (the train_worker helper), kill, resume, two network namespaces,
# overlapped vs post-backward all-reduce. nccl_test / amp_cuda_test (label cuda): `d3flow train` on NCCL with
# bf16 (built everywhere, skipped without a GPU; run with `ctest -L cuda`).
if(NOT TARGET d3flow_trainer)
  return()
endif()
d3flow_add_test(NAME trainer/unit_test TORCH SOURCES trainer_test.cc DEPS d3flow_trainer TIMEOUT 120
                ARGS --gtest_filter=Sampler.*:Schedule.*:Checkpoint.*:Options.*:Guard.*)
add_test(NAME trainer/label_free_test COMMAND trainer_unit_test --gtest_filter=LabelFree.*)
add_test(NAME trainer/learning_test COMMAND trainer_unit_test --gtest_filter=Learning.*)
add_test(NAME trainer/metrics_test COMMAND trainer_unit_test --gtest_filter=Metrics.*)
add_test(NAME trainer/amp_test COMMAND trainer_unit_test --gtest_filter=Amp.*)
set_tests_properties(trainer/label_free_test trainer/learning_test trainer/metrics_test trainer/amp_test
                     PROPERTIES TIMEOUT 120)

# overfit_test: the learnability probe's GT measurements and a CPU overfit of D3FlowNet on one tiny clip.
d3flow_add_test(NAME trainer/overfit_test TORCH SOURCES overfit_test.cc DEPS d3flow_trainer TIMEOUT 600)  # ~90 s alone; up to 300 s beside -j2 builds
# learnability_mask_test: issue 16 item 1 on the CPU -- on held-out street clip 903 (3 movers, 128x96, 6 frames),
# from the bundled models/*.pt, the mask learns the movers (IoU >= 0.5), EPE < 1 px (1/8 grid), pose error <= half
# the epipolar init's; the training loader reads no ground truth.
# It prepares its clip with `d3flow prepare`'s library call (OpenCV: pair selection and the epipolar init), so it is
# built only with OpenCV (not on the GPU machine).
if(D3FLOW_WITH_OPENCV)
  d3flow_add_test(NAME trainer/learnability_mask_test TORCH SOURCES learnability_mask_test.cc DEPS d3flow_trainer
                  TIMEOUT 1200)  # 130 s CPU on 1 thread: 200-270 s wall beside other builds, 600 s beside overfit_test
endif()
# overfit_test trains on 2 threads: under `ctest -j2` it takes both slots, so the two overfits never share the cores
# (beside each other overfit_test ran past its 600 s limit once, session 23).
set_tests_properties(trainer/overfit_test PROPERTIES PROCESSORS 2)
# mask_iou_test: `d3flow mask-iou` against brute force and with a model whose mask is known.
d3flow_add_test(NAME trainer/mask_iou_test TORCH SOURCES mask_iou_test.cc DEPS d3flow_trainer TIMEOUT 300)

add_executable(trainer_train_worker train_worker.cc)
target_include_directories(trainer_train_worker PRIVATE ${PROJECT_SOURCE_DIR} ${CMAKE_BINARY_DIR}/generated)
target_compile_options(trainer_train_worker PRIVATE ${D3FLOW_WARNINGS})
target_link_libraries(trainer_train_worker PRIVATE d3flow_trainer ${TORCH_LIBRARIES})
d3flow_reuse_pch_in_executable(trainer_train_worker)
if(D3FLOW_HAVE_C10D_GLOO)
  d3flow_add_test(NAME trainer/distributed_test TORCH SOURCES distributed_test.cc DEPS d3flow_trainer TIMEOUT 120
                  DEFINES D3FLOW_TRAIN_WORKER="$<TARGET_FILE:trainer_train_worker>")
  add_dependencies(trainer_distributed_test trainer_train_worker)
endif()

if(TARGET d3flow)
  d3flow_add_test(NAME trainer/nccl_test TORCH SOURCES gpu_test.cc DEPS d3flow_trainer TIMEOUT 900 LABELS cuda
                  DEFINES D3FLOW_CLI="$<TARGET_FILE:d3flow>" ARGS --gtest_filter=Nccl.*)
  add_dependencies(trainer_nccl_test d3flow)
  add_test(NAME trainer/amp_cuda_test COMMAND trainer_nccl_test --gtest_filter=AmpCuda.*)
  set_tests_properties(trainer/amp_cuda_test PROPERTIES TIMEOUT 300 LABELS cuda)
endif()
