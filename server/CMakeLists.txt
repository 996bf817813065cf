# server: gRPC EvaluationService (job manager, worker pool, auth, TLS, drain, metrics) and its client library.
# Everything here needs gRPC (D3FLOW_WITH_GRPC; on the GPU machine from the packed Debian files, .deps/grpc, see
# scripts/pack_grpc_deps.sh). Images decode through dataloader/image_io.h (OpenCV's codecs or stb); OpenCV is only
# used, when present, for the axes and labels of `d3flow submit --plot` (evaluator/chart.h).
if(NOT D3FLOW_WITH_GRPC)
  message(STATUS "server: skipped (needs D3FLOW_WITH_GRPC)")
  return()
endif()
add_subdirectory(${PROJECT_SOURCE_DIR}/proto ${CMAKE_BINARY_DIR}/proto)
set(_srv_opencv)
if(D3FLOW_WITH_OPENCV)
  find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
  set(_srv_opencv ${OpenCV_LIBS} d3flow_chart)  # the plot's axes and labels (evaluator/chart.h)
endif()
if(NOT TARGET SQLite::SQLite3)
  find_package(SQLite3 REQUIRED)  # the durable job store (Debian libsqlite3-dev; the gRPC pack carries it)
endif()

set(_srv_sources options.cc image_codec.cc upload.cc upload_spool.cc job_store.cc job_manager.cc service.cc server.cc serve.cc client.cc convert.cc trajectory_plot.cc)
# d3flow_proto (and with it gRPC's -pthread) stays PRIVATE: no public server header includes gRPC, and the CLI,
# which reuses the torch PCH, must not inherit _REENTRANT (the PCH would be rejected).
set(_srv_deps d3flow_evaluator d3flow_dataloader d3flow_common)
# The real SLAM runner, once evaluator/slam_runner.h builds (helper "slam"): its adapter is the only torch user, so
# it is a library of its own (reusing the torch PCH) and d3flow_server stays torch-free.
if(TARGET d3flow_evaluator_slam)
  d3flow_add_library(NAME d3flow_server_slam TORCH SOURCES slam_job_runner.cc DEPS d3flow_evaluator_slam)
  list(APPEND _srv_deps d3flow_server_slam)
else()
  list(APPEND _srv_sources no_slam_runner.cc)
endif()
d3flow_add_library(NAME d3flow_server SOURCES ${_srv_sources} DEPS ${_srv_deps}
                   PRIVATE_DEPS d3flow_proto gRPC::grpc++_reflection ${_srv_opencv} SQLite::SQLite3)
if(D3FLOW_WITH_OPENCV)
  target_include_directories(d3flow_server PRIVATE ${OpenCV_INCLUDE_DIRS})
  set_source_files_properties(trajectory_plot.cc PROPERTIES COMPILE_DEFINITIONS D3FLOW_SERVER_HAS_OPENCV=1)
endif()
