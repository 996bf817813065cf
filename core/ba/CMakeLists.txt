# core/ba: the dense bundle-adjustment (DBA) layer -- Gauss-Newton over SE3 poses and inverse depths with the
# Schur complement of the per-pixel depth block, written in batched torch ops (CPU/CUDA, differentiable).
d3flow_add_library(NAME d3flow_ba TORCH SOURCES dba.cc ba_assembly.cc DEPS d3flow_geometry d3flow_common)
