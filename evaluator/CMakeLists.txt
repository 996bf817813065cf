# evaluator: trajectory IO, association, alignment, ATE/RPE, reports (torch-free: Eigen + d3flow_align).
d3flow_add_library(NAME d3flow_evaluator
                   SOURCES trajectory.cc association.cc metrics.cc evaluate.cc
                   DEPS d3flow_align d3flow_common Eigen3::Eigen)
