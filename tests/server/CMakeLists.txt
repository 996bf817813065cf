# server tests: a real server on 127.0.0.1 (free ports) with a small test VO runner; drain via a child process;
# /metrics through promtool; deploy/ configs through promtool; `d3flow submit` end to end.
if(TARGET d3flow_server)
  if(D3FLOW_WITH_OPENCV)
    find_package(OpenCV REQUIRED COMPONENTS core imgproc features2d calib3d)
    add_library(d3flow_test_vo_runner STATIC vo_runner.cc)
    target_include_directories(d3flow_test_vo_runner PRIVATE ${OpenCV_INCLUDE_DIRS})
    target_link_libraries(d3flow_test_vo_runner PRIVATE ${OpenCV_LIBS})
  else()
    # No OpenCV (GPU machine): the same test runner class with ground-truth motion instead of ORB odometry.
    add_library(d3flow_test_vo_runner STATIC vo_runner_gt.cc)
  endif()
  target_include_directories(d3flow_test_vo_runner PUBLIC ${PROJECT_SOURCE_DIR} ${CMAKE_BINARY_DIR}/generated)
  target_compile_options(d3flow_test_vo_runner PRIVATE ${D3FLOW_WARNINGS})
  target_link_libraries(d3flow_test_vo_runner PUBLIC d3flow_server)

  d3flow_add_test(NAME server/service_test SOURCES service_test.cc DEPS d3flow_test_vo_runner d3flow_proto
                  TIMEOUT 120)
  d3flow_add_test(NAME server/concurrency_test SOURCES concurrency_test.cc DEPS d3flow_test_vo_runner d3flow_proto
                  TIMEOUT 120)
  find_program(D3FLOW_PROMETHEUS prometheus)
  if(NOT D3FLOW_PROMETHEUS)
    set(D3FLOW_PROMETHEUS "")
  endif()
  d3flow_add_test(NAME server/prometheus_scrape_test SOURCES prometheus_scrape_test.cc
                  DEPS d3flow_test_vo_runner d3flow_proto TIMEOUT 180 DEFINES D3FLOW_PROMETHEUS="${D3FLOW_PROMETHEUS}")
  d3flow_add_test(NAME server/metrics_test SOURCES metrics_test.cc DEPS d3flow_test_vo_runner d3flow_proto
                  TIMEOUT 120 DEFINES D3FLOW_PROMTOOL="${D3FLOW_PROMTOOL}")

  add_executable(server_test_serve serve_main.cc)
  target_compile_options(server_test_serve PRIVATE ${D3FLOW_WARNINGS})
  target_link_libraries(server_test_serve PRIVATE d3flow_test_vo_runner)
  d3flow_add_test(NAME server/drain_test SOURCES drain_test.cc DEPS d3flow_test_vo_runner d3flow_proto TIMEOUT 120
                  DEFINES D3FLOW_TEST_SERVE_BIN="$<TARGET_FILE:server_test_serve>")
  add_dependencies(server_drain_test server_test_serve)
  # Durable job store: kill -9 / restart of real server processes on one --state-dir (restart_test), and the
  # short soak (many small jobs from several clients, a kill -9 and restart in the middle; tests/server/soak.sh
  # runs the long one).
  d3flow_add_test(NAME server/restart_test SOURCES restart_test.cc DEPS d3flow_test_vo_runner d3flow_proto
                  TIMEOUT 240 DEFINES D3FLOW_TEST_SERVE_BIN="$<TARGET_FILE:server_test_serve>")
  add_dependencies(server_restart_test server_test_serve)
  d3flow_add_test(NAME server/soak_test SOURCES soak_test.cc DEPS d3flow_test_vo_runner d3flow_proto
                  TIMEOUT 180 DEFINES D3FLOW_TEST_SERVE_BIN="$<TARGET_FILE:server_test_serve>")
  add_dependencies(server_soak_test server_test_serve)

  # Once the SLAM adapter is in d3flow_server (target d3flow_evaluator_slam exists): service == direct run.
  if(TARGET d3flow_evaluator_slam)
    # Not TORCH (PCH): gRPC's -pthread would make the torch PCH invalid; torch comes through d3flow_evaluator_slam.
    d3flow_add_test(NAME server/slam_equivalence_test SOURCES slam_equivalence_test.cc
                    DEPS d3flow_test_vo_runner d3flow_proto d3flow_evaluator_slam TIMEOUT 120)
    # Out of memory in the product runner -> the job FAILED / RESOURCE_EXHAUSTED, the next job succeeds.
    d3flow_add_test(NAME server/slam_oom_test SOURCES slam_oom_test.cc
                    DEPS d3flow_test_vo_runner d3flow_proto d3flow_evaluator_slam TIMEOUT 120)
  endif()

  if(TARGET d3flow)
    d3flow_add_test(NAME server/submit_cli_test SOURCES submit_cli_test.cc DEPS d3flow_test_vo_runner d3flow_proto
                    TIMEOUT 120 DEFINES D3FLOW_BIN="$<TARGET_FILE:d3flow>")
    add_dependencies(server_submit_cli_test d3flow)
  endif()
endif()

# Sanitizer build (tests/server/sanitize.sh: clang, -fsanitize=address,undefined,fuzzer-no-link, torch-free part
# only): the service and concurrency tests carry the label "sanitize"; the libFuzzer targets run for a bounded time.
option(D3FLOW_SANITIZE_TESTS "Label the sanitizer tests and add the libFuzzer targets (sanitizer build)" OFF)
set(D3FLOW_FUZZ_SECONDS 60 CACHE STRING "libFuzzer -max_total_time per target in the sanitizer build")
if(D3FLOW_SANITIZE_TESTS AND TARGET d3flow_server)
  set(_san_env "ASAN_OPTIONS=detect_leaks=1:abort_on_error=1:detect_stack_use_after_return=1:strict_string_checks=1"
               "UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1"
               "LSAN_OPTIONS=suppressions=${CMAKE_CURRENT_SOURCE_DIR}/lsan.supp:print_suppressions=0")
  foreach(_t server/service_test server/concurrency_test server/restart_test)
    set_tests_properties(${_t} PROPERTIES LABELS sanitize ENVIRONMENT "${_san_env}" TIMEOUT 600)
  endforeach()
  # The test data generator (synthetic rendering) is not what is under test and is slow instrumented: plain -O2.
  if(TARGET d3flow_dataloader)
    target_compile_options(d3flow_dataloader PRIVATE -O2 -fno-sanitize=all)
    # ... except the image codec wrapper (dataloader/image_io.cc), which decodes the uploads the service and the
    # fuzzers feed it: it stays instrumented (source options come after the target's on the command line).
    set_source_files_properties(${PROJECT_SOURCE_DIR}/dataloader/image_io.cc DIRECTORY ${PROJECT_SOURCE_DIR}/dataloader
                                PROPERTIES COMPILE_OPTIONS
        "-fsanitize=address,undefined;-fno-sanitize-recover=undefined;-fsanitize=fuzzer-no-link")
  endif()
  if(CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    find_package(OpenCV REQUIRED COMPONENTS core imgcodecs)
    foreach(_f fuzz_submit fuzz_image)
      add_executable(server_${_f} ${_f}.cc)
      target_compile_options(server_${_f} PRIVATE ${D3FLOW_WARNINGS} -fsanitize=fuzzer)
      target_link_options(server_${_f} PRIVATE -fsanitize=fuzzer)
      target_include_directories(server_${_f} PRIVATE ${PROJECT_SOURCE_DIR} ${CMAKE_BINARY_DIR}/generated
                                 ${OpenCV_INCLUDE_DIRS})
      target_link_libraries(server_${_f} PRIVATE d3flow_server d3flow_proto ${OpenCV_LIBS})
      # The committed seeds are read-only input; new inputs go to the build tree's corpus.
      add_test(NAME server/${_f}
               COMMAND ${CMAKE_COMMAND} -E env ${_san_env}
                       ${CMAKE_CURRENT_SOURCE_DIR}/run_fuzz.sh $<TARGET_FILE:server_${_f}> ${D3FLOW_FUZZ_SECONDS}
                       ${CMAKE_CURRENT_BINARY_DIR}/fuzz_corpus/${_f} ${CMAKE_CURRENT_SOURCE_DIR}/fuzz_corpus/${_f})
      set_tests_properties(server/${_f} PROPERTIES LABELS sanitize TIMEOUT 600)
    endforeach()
  endif()
endif()

# deploy/: Prometheus config and alert rules through promtool, dashboards and manifests parse.
if(D3FLOW_PROMTOOL)
  add_test(NAME server/deploy_config_test
           COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/check_deploy.sh ${PROJECT_SOURCE_DIR} ${D3FLOW_PROMTOOL})
  set_tests_properties(server/deploy_config_test PROPERTIES TIMEOUT 60)
endif()

# cmake/D3flowGrpcPack.cmake when protobuf's targets already exist as ALIASes (the GPU machine, session 13).
add_test(NAME server/grpc_pack_alias_test COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/check_grpc_pack_alias.sh ${PROJECT_SOURCE_DIR})
set_tests_properties(server/grpc_pack_alias_test PROPERTIES TIMEOUT 120)
