d3flow_add_test(NAME core/geometry/lie_test TORCH SOURCES lie_test.cc DEPS d3flow_geometry)
d3flow_add_test(NAME core/geometry/projective_test TORCH SOURCES projective_test.cc DEPS d3flow_geometry Eigen3::Eigen)
# The same suites on CUDA tensors (skipped when no GPU; run with `ctest -L cuda`).
d3flow_add_test(NAME core/geometry/lie_cuda_test TORCH SOURCES lie_test.cc DEPS d3flow_geometry
                DEFINES D3FLOW_TEST_CUDA=1 LABELS cuda)
d3flow_add_test(NAME core/geometry/projective_cuda_test TORCH SOURCES projective_test.cc DEPS d3flow_geometry Eigen3::Eigen
                DEFINES D3FLOW_TEST_CUDA=1 LABELS cuda)
d3flow_add_test(NAME core/geometry/align_test SOURCES align_test.cc DEPS d3flow_align)
# pose.h's InterpolatePose against the tensor SE3 interpolation (torch only as the reference).
d3flow_add_test(NAME core/geometry/pose_test TORCH SOURCES pose_test.cc DEPS d3flow_geometry Eigen3::Eigen)
