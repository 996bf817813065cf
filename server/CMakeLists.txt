# server: gRPC EvaluationService (job manager, worker pool, auth, TLS, drain, metrics) and its client library.
# Everything here needs gRPC (D3FLOW_WITH_GRPC) and OpenCV's image codecs; the GPU machine skips it.
if(NOT D3FLOW_WITH_GRPC OR NOT D3FLOW_WITH_OPENCV)
  message(STATUS "server: skipped (needs D3FLOW_WITH_GRPC and D3FLOW_WITH_OPENCV)")
  return()
endif()
add_subdirectory(${PROJECT_SOURCE_DIR}/proto ${CMAKE_BINARY_DIR}/proto)
find_package(OpenCV REQUIRED COMPONENTS core imgcodecs)

set(_srv_sources options.cc image_codec.cc job_manager.cc service.cc server.cc serve.cc client.cc convert.cc trajectory_plot.cc)
set(_srv_deps d3flow_proto d3flow_evaluator d3flow_dataloader d3flow_common)
# The real SLAM runner, once evaluator/slam_runner.h builds (helper "slam").
if(TARGET d3flow_evaluator_slam)
  list(APPEND _srv_sources slam_job_runner.cc)
  list(APPEND _srv_deps d3flow_evaluator_slam)
  set(_srv_has_slam ON)
else()
  list(APPEND _srv_sources no_slam_runner.cc)
  set(_srv_has_slam OFF)
endif()
if(_srv_has_slam)
  d3flow_add_library(NAME d3flow_server TORCH SOURCES ${_srv_sources} DEPS ${_srv_deps}
                     PRIVATE_DEPS gRPC::grpc++_reflection ${OpenCV_LIBS})
  target_compile_definitions(d3flow_server PUBLIC D3FLOW_SERVER_HAS_SLAM=1)
else()
  d3flow_add_library(NAME d3flow_server SOURCES ${_srv_sources} DEPS ${_srv_deps}
                     PRIVATE_DEPS gRPC::grpc++_reflection ${OpenCV_LIBS})
endif()
target_include_directories(d3flow_server PRIVATE ${OpenCV_INCLUDE_DIRS})
