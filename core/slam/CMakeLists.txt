# core/slam: the D3FlowSLAM system on DROID-SLAM's design -- frame buffer, motion filter, factor graph,
# frontend, backend, trajectory filler -- around an UpdateOperator (D3FlowNet or a ground-truth oracle).
d3flow_add_library(NAME d3flow_slam TORCH
    SOURCES frame_buffer.cc factor_graph.cc net_operator.cc oracle.cc slam.cc options.cc profile.cc
    DEPS d3flow_net d3flow_ba d3flow_ops d3flow_geometry d3flow_common Eigen3::Eigen)
