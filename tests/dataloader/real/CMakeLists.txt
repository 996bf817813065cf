# dataloader/real tests: each real-dataset reader on a synthetic fixture in its layout (warp checks), the readers
# on the shipped real data (KITTI 00, EuRoC V1_01), and the "dino" prior provider.
if(TARGET d3flow_dataloader_real AND D3FLOW_WITH_OPENCV)
  find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs features2d calib3d)
  d3flow_add_test(NAME dataloader/real/real_readers_test SOURCES real_readers_test.cc
                  DEPS d3flow_dataloader_real d3flow_dataloader ${OpenCV_LIBS} TIMEOUT 120)
  d3flow_add_test(NAME dataloader/real/real_data_test SOURCES real_data_test.cc
                  DEPS d3flow_dataloader_real d3flow_dataloader ${OpenCV_LIBS} TIMEOUT 120)
  target_include_directories(dataloader_real_real_readers_test PRIVATE ${OpenCV_INCLUDE_DIRS})
  target_include_directories(dataloader_real_real_data_test PRIVATE ${OpenCV_INCLUDE_DIRS})
endif()
if(TARGET d3flow_dino_prior)
  d3flow_add_test(NAME dataloader/real/dino_prior_test TORCH SOURCES dino_prior_test.cc
                  DEPS d3flow_dino_prior d3flow_dataloader TIMEOUT 120)
endif()
