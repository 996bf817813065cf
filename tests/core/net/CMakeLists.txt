d3flow_add_test(NAME core/net/d3flow_net_test TORCH SOURCES d3flow_net_test.cc DEPS d3flow_net TIMEOUT 120)
