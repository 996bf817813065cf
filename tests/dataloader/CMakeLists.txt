# dataloader tests: npy/npz, generator ground truth, readers (warp), shards, prepare end-to-end, bad input (CLI).
find_program(D3FLOW_TEST_PYTHON3 NAMES python3 PATHS /usr/bin NO_DEFAULT_PATH)
if(NOT D3FLOW_TEST_PYTHON3)
  find_program(D3FLOW_TEST_PYTHON3 NAMES python3)
endif()
d3flow_add_test(NAME dataloader/npy_test SOURCES npy_test.cc DEPS d3flow_dataloader TIMEOUT 60
                DEFINES D3FLOW_TEST_PYTHON="${D3FLOW_TEST_PYTHON3}")
d3flow_add_test(NAME dataloader/shard_test SOURCES shard_test.cc DEPS d3flow_dataloader TIMEOUT 60)
d3flow_add_test(NAME dataloader/shard_v2_test SOURCES shard_v2_test.cc DEPS d3flow_dataloader TIMEOUT 60)
# The image codec interface, in whichever backend the build has (OpenCV or stb).
d3flow_add_test(NAME dataloader/image_io_test SOURCES image_io_test.cc DEPS d3flow_dataloader TIMEOUT 60)
# Stereo rectification without OpenCV (rectify.h): its own checks in every build, OpenCV as the reference here.
d3flow_add_test(NAME dataloader/rectify_test SOURCES rectify_test.cc DEPS d3flow_dataloader TIMEOUT 60)
if(D3FLOW_WITH_OPENCV)
  find_package(OpenCV REQUIRED COMPONENTS core imgproc calib3d)
  target_include_directories(dataloader_rectify_test PRIVATE ${OpenCV_INCLUDE_DIRS})
  target_link_libraries(dataloader_rectify_test PRIVATE ${OpenCV_LIBS})
endif()
if(D3FLOW_WITH_OPENCV)
  d3flow_add_test(NAME dataloader/synth_test SOURCES synth_test.cc DEPS d3flow_dataloader TIMEOUT 120)
  d3flow_add_test(NAME dataloader/readers_test SOURCES readers_test.cc DEPS d3flow_dataloader TIMEOUT 120)
  d3flow_add_test(NAME dataloader/prepare_test SOURCES prepare_test.cc DEPS d3flow_dataloader TIMEOUT 120
                  DEFINES D3FLOW_TEST_PYTHON="${D3FLOW_TEST_PYTHON3}"
                          D3FLOW_H5_CHECK_SCRIPT="${CMAKE_CURRENT_SOURCE_DIR}/check_shard.py")
  if(TARGET d3flow)
    d3flow_add_test(NAME dataloader/bad_input_test SOURCES bad_input_test.cc DEPS d3flow_dataloader TIMEOUT 120
                    DEFINES D3FLOW_BIN="$<TARGET_FILE:d3flow>")
    add_dependencies(dataloader_bad_input_test d3flow)
  endif()
endif()
# The "dino" prior provider (dataloader/dino_prior.cc; torch).
if(TARGET d3flow_dino_prior)
  d3flow_add_test(NAME dataloader/dino_prior_test TORCH SOURCES dino_prior_test.cc
                  DEPS d3flow_dino_prior d3flow_dataloader TIMEOUT 120)
endif()
