# core/losses: the self-supervised losses of D3FlowSLAM (paper §3.4) and DROID's supervised baseline losses.
d3flow_add_library(NAME d3flow_losses TORCH SOURCES photometric.cc losses.cc supervised.cc
    DEPS d3flow_geometry d3flow_common)
