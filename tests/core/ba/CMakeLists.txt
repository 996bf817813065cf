d3flow_add_test(NAME core/ba/dba_test TORCH SOURCES dba_test.cc DEPS d3flow_ba TIMEOUT 120)
# The sparse per-edge Schur solve against the dense-E reference (values and gradients).
d3flow_add_test(NAME core/ba/dba_sparse_test TORCH SOURCES dba_sparse_test.cc DEPS d3flow_ba TIMEOUT 120)
