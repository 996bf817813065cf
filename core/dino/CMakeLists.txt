# core/dino: DINO ViT-S/8 and ViT-S/16 (official checkpoint names), torch.save zip reader, k-means and the
# foreground clustering of Amir et al. 2021 that gives the DINO prior mask (torch; CPU and CUDA through torch).
d3flow_add_library(NAME d3flow_dino TORCH
    SOURCES vit.cc state_dict.cc kmeans.cc foreground.cc
    DEPS d3flow_common)

# The CLI links the libraries of a fixed list (cli/CMakeLists.txt); until d3flow_dino is on it, link it here once
# the d3flow target exists (deferred to the end of the top-level directory). Harmless when it is on the list.
function(_d3flow_dino_link_cli)
  if(TARGET d3flow)
    target_link_libraries(d3flow PRIVATE d3flow_dino)
    if(TARGET d3flow_dino_prior)
      target_link_libraries(d3flow PRIVATE d3flow_dino_prior)
      target_compile_definitions(d3flow PRIVATE D3FLOW_DINO_PRIOR_AVAILABLE=1)
    endif()
  endif()
endfunction()
cmake_language(DEFER DIRECTORY ${PROJECT_SOURCE_DIR} CALL _d3flow_dino_link_cli)
