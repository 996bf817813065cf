d3flow_add_test(NAME common/metrics_test SOURCES metrics_test.cc DEPS d3flow_common
                DEFINES D3FLOW_PROMTOOL="${D3FLOW_PROMTOOL}")
d3flow_add_test(NAME common/error_test SOURCES error_test.cc DEPS d3flow_common)
d3flow_add_test(NAME common/dir_test SOURCES dir_test.cc DEPS d3flow_common)
