# core/dino tests: torch.save zip reader, ViT in the official key layout (CPU; GPU labelled cuda), k-means and the
# foreground clustering.
if(TARGET d3flow_dino)
  d3flow_add_test(NAME core/dino/state_dict_test TORCH SOURCES state_dict_test.cc DEPS d3flow_dino TIMEOUT 120)
  d3flow_add_test(NAME core/dino/vit_test TORCH SOURCES vit_test.cc DEPS d3flow_dino TIMEOUT 120)
  d3flow_add_test(NAME core/dino/kmeans_test TORCH SOURCES kmeans_test.cc DEPS d3flow_dino TIMEOUT 120)
  d3flow_add_test(NAME core/dino/dino_cuda_test TORCH SOURCES dino_cuda_test.cc DEPS d3flow_dino TIMEOUT 120
                  LABELS cuda)
endif()
