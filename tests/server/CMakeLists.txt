# server tests: a real server on 127.0.0.1 (free ports) with a small test VO runner; drain via a child process;
# /metrics through promtool; deploy/ configs through promtool; `d3flow submit` end to end.
if(TARGET d3flow_server)
  find_package(OpenCV REQUIRED COMPONENTS core imgproc features2d calib3d)
  add_library(d3flow_test_vo_runner STATIC vo_runner.cc)
  target_include_directories(d3flow_test_vo_runner PUBLIC ${PROJECT_SOURCE_DIR} ${CMAKE_BINARY_DIR}/generated
                             PRIVATE ${OpenCV_INCLUDE_DIRS})
  target_compile_options(d3flow_test_vo_runner PRIVATE ${D3FLOW_WARNINGS})
  target_link_libraries(d3flow_test_vo_runner PUBLIC d3flow_server PRIVATE ${OpenCV_LIBS})

  d3flow_add_test(NAME server/service_test SOURCES service_test.cc DEPS d3flow_test_vo_runner d3flow_proto
                  TIMEOUT 120)
  d3flow_add_test(NAME server/metrics_test SOURCES metrics_test.cc DEPS d3flow_test_vo_runner d3flow_proto
                  TIMEOUT 120 DEFINES D3FLOW_PROMTOOL="${D3FLOW_PROMTOOL}")

  add_executable(server_test_serve serve_main.cc)
  target_compile_options(server_test_serve PRIVATE ${D3FLOW_WARNINGS})
  target_link_libraries(server_test_serve PRIVATE d3flow_test_vo_runner)
  d3flow_add_test(NAME server/drain_test SOURCES drain_test.cc DEPS d3flow_test_vo_runner d3flow_proto TIMEOUT 120
                  DEFINES D3FLOW_TEST_SERVE_BIN="$<TARGET_FILE:server_test_serve>")
  add_dependencies(server_drain_test server_test_serve)

  # Once the SLAM adapter is in d3flow_server (target d3flow_evaluator_slam exists): service == direct run.
  if(TARGET d3flow_evaluator_slam)
    # Not TORCH (PCH): gRPC's -pthread would make the torch PCH invalid; torch comes through d3flow_evaluator_slam.
    d3flow_add_test(NAME server/slam_equivalence_test SOURCES slam_equivalence_test.cc
                    DEPS d3flow_test_vo_runner d3flow_proto d3flow_evaluator_slam TIMEOUT 120)
  endif()

  if(TARGET d3flow)
    d3flow_add_test(NAME server/submit_cli_test SOURCES submit_cli_test.cc DEPS d3flow_test_vo_runner d3flow_proto
                    TIMEOUT 120 DEFINES D3FLOW_BIN="$<TARGET_FILE:d3flow>")
    add_dependencies(server_submit_cli_test d3flow)
  endif()
endif()

# deploy/: Prometheus config and alert rules through promtool, dashboards and manifests parse.
if(D3FLOW_PROMTOOL)
  add_test(NAME server/deploy_config_test
           COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/check_deploy.sh ${PROJECT_SOURCE_DIR} ${D3FLOW_PROMTOOL})
  set_tests_properties(server/deploy_config_test PROPERTIES TIMEOUT 60)
endif()
