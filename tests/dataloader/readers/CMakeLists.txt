# dataloader/readers tests: each real-dataset reader on a synthetic fixture in its layout (warp checks) and the
# readers on the shipped real data (KITTI 00, EuRoC V1_01). TartanAir / PointOdyssey / image folders:
# tests/dataloader/readers_test.cc.
if(D3FLOW_WITH_OPENCV)
  find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs features2d calib3d)
  d3flow_add_test(NAME dataloader/readers/real_readers_test SOURCES real_readers_test.cc
                  DEPS d3flow_dataloader ${OpenCV_LIBS} TIMEOUT 120)
  d3flow_add_test(NAME dataloader/readers/real_data_test SOURCES real_data_test.cc
                  DEPS d3flow_dataloader ${OpenCV_LIBS} TIMEOUT 120)
  target_include_directories(dataloader_readers_real_readers_test PRIVATE ${OpenCV_INCLUDE_DIRS})
  target_include_directories(dataloader_readers_real_data_test PRIVATE ${OpenCV_INCLUDE_DIRS})
endif()
