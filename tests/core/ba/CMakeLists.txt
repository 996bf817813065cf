d3flow_add_test(NAME core/ba/dba_test TORCH SOURCES dba_test.cc DEPS d3flow_ba TIMEOUT 120)
