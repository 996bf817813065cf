# evaluator: trajectory IO, association, alignment, ATE/RPE, reports (torch-free: Eigen + d3flow_align).
d3flow_add_library(NAME d3flow_evaluator
                   SOURCES trajectory.cc association.cc ape_rpe.cc evaluate.cc
                   DEPS d3flow_align d3flow_common Eigen3::Eigen)

# Charts with axes (OpenCV drawing, torch-free): every picture the tools write (evaluator/chart.h).
if(D3FLOW_WITH_OPENCV)
  find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
  d3flow_add_library(NAME d3flow_chart SOURCES chart.cc loss_plot.cc DEPS d3flow_common ${OpenCV_LIBS})
  target_include_directories(d3flow_chart SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})
endif()

# SLAM runner, benchmark tables, PLY, and (with OpenCV) plots and the classical VO baseline: needs torch, the SLAM
# and the dataloader, so it is a separate library and d3flow_evaluator stays torch-free.
if(TARGET d3flow_slam AND TARGET d3flow_dataloader)
  set(_es_sources slam_runner.cc oracle_source.cc report.cc ply.cc dataset_source.cc)
  set(_es_private)
  if(D3FLOW_WITH_OPENCV)
    find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs features2d calib3d)
    list(APPEND _es_sources plot.cc baseline_vo.cc)
    list(APPEND _es_private ${OpenCV_LIBS} d3flow_chart)
  endif()
  d3flow_add_library(NAME d3flow_evaluator_slam TORCH SOURCES ${_es_sources}
                     DEPS d3flow_evaluator d3flow_slam d3flow_dataloader PRIVATE_DEPS ${_es_private})
  if(D3FLOW_WITH_OPENCV)
    target_include_directories(d3flow_evaluator_slam PRIVATE ${OpenCV_INCLUDE_DIRS})
    target_compile_definitions(d3flow_evaluator_slam PUBLIC D3FLOW_EVALUATOR_HAS_OPENCV=1)
  endif()
endif()
