# core/net: DROID's encoders, the D3Flow dynamic update module, convex upsampling, D3FlowNet and its weights.
d3flow_add_library(NAME d3flow_net TORCH
    SOURCES extractor.cc update.cc upsample.cc d3flow_net.cc weights.cc
    DEPS d3flow_ops d3flow_ba d3flow_geometry d3flow_common)
