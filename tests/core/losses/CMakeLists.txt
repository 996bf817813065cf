# core/losses tests: SSIM vs a per-window formula, zero loss on a static identity pair, the artificial mask,
# finite-difference gradients, the supervised baseline.
if(TARGET d3flow_losses)
  d3flow_add_test(NAME core/losses/losses_test TORCH SOURCES losses_test.cc DEPS d3flow_losses TIMEOUT 120)
endif()
