# core/geometry: SE3/Sim3 on tensors with tangent-space autograd, projective ops (torch);
# trajectory alignment (Eigen only, torch-free so the evaluator can use it without torch); pose.h (header-only,
# Eigen; its users link Eigen3::Eigen): the 7-vector pose type of every layer.
d3flow_add_library(NAME d3flow_geometry TORCH SOURCES lie.cc projective.cc DEPS d3flow_common)
d3flow_add_library(NAME d3flow_align SOURCES align.cc DEPS Eigen3::Eigen)
