# core/dino: DINO ViT-S/8 and ViT-S/16 (official checkpoint names), torch.save zip reader, k-means and the
# foreground clustering of Amir et al. 2021 that gives the DINO prior mask (torch; CPU and CUDA through torch).
d3flow_add_library(NAME d3flow_dino TORCH
    SOURCES vit.cc state_dict.cc kmeans.cc foreground.cc
    DEPS d3flow_common)
