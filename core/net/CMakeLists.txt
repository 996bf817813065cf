# core/net: DROID's encoders, the D3Flow dynamic update module, convex upsampling, D3FlowNet and its weights; the
# update network's per-edge pass as CUDA graphs (update_graphs.h; the graphs only with D3FLOW_WITH_CUDA, eager
# otherwise); fixed-shape per-frame computations as CUDA graphs (call_graphs.h: the SLAM's encoder pass).
d3flow_add_library(NAME d3flow_net TORCH
    SOURCES extractor.cc update.cc update_graphs.cc call_graphs.cc upsample.cc d3flow_net.cc weights.cc
    DEPS d3flow_ops d3flow_ba d3flow_geometry d3flow_common
    CUDA_SOURCES cuda/update_graphs_cuda.cc cuda/call_graphs_cuda.cc)
