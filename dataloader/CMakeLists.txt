# dataloader: dataset readers, synthetic generator, HDF5 shards, pair selection, prior masks, prepare (torch-free).
# The shard reader/writer, npy/npz, the generator, the dataset readers (readers/: TartanAir, PointOdyssey, TUM, EuRoC
# mono / raw, KITTI, VKITTI2, image folders) and the image codec (image_io.h: OpenCV's, else stb + zlib) need only
# HDF5 + zlib + Eigen + stb (GPU machine), EuRoC stereo rectification included (rectify.h, OpenCV's algorithm
# in Eigen); pair selection, saliency and prepare need OpenCV.
find_package(HDF5 REQUIRED COMPONENTS C)
find_package(ZLIB REQUIRED)
# stb_image / stb_image_write (header-only JPEG codec of shard format v2): Debian's libstb-dev puts them in
# /usr/include/stb; machines without it get a copy in .deps/stb (`cp -r /usr/include/stb .deps/stb`).
find_path(D3FLOW_STB_INCLUDE_DIR stb_image.h
          PATHS ${PROJECT_SOURCE_DIR}/.deps/stb /usr/include/stb /usr/local/include/stb NO_DEFAULT_PATH)
if(NOT D3FLOW_STB_INCLUDE_DIR OR NOT EXISTS ${D3FLOW_STB_INCLUDE_DIR}/stb_image_write.h)
  message(FATAL_ERROR "stb_image.h / stb_image_write.h not found in .deps/stb or /usr/include/stb: "
                      "apt-get install libstb-dev, or copy /usr/include/stb to .deps/stb")
endif()

# One reader per dataset (readers/*.cc) behind readers.h.
set(_dl_readers readers/reader_util.cc readers/tartanair.cc readers/pointodyssey.cc readers/image_folder.cc
                readers/tum.cc readers/euroc.cc readers/kitti.cc readers/vkitti2.cc)
set(_dl_sources file_util.cc npy.cc sequence.cc synth.cc h5_util.cc shard_writer.cc shard_reader.cc priors.cc stb.cc
                jpeg.cc image_io.cc synth_io.cc rectify.cc readers.cc ${_dl_readers})
set(_dl_deps d3flow_common Eigen3::Eigen Threads::Threads)
set(_dl_private ZLIB::ZLIB ${HDF5_C_LIBRARIES})
if(D3FLOW_WITH_OPENCV)
  find_package(OpenCV QUIET COMPONENTS core imgproc imgcodecs features2d calib3d video saliency)
  if(NOT OpenCV_FOUND)
    find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs features2d calib3d video)
    set(_dl_saliency OFF)
  else()
    set(_dl_saliency ON)
  endif()
  list(APPEND _dl_sources pairs.cc saliency_prior.cc prepare.cc bench_data.cc)
  # One codec interface, two backends: OpenCV's imgcodecs here (the behaviour of earlier builds), stb otherwise.
  set_source_files_properties(image_io.cc PROPERTIES COMPILE_DEFINITIONS D3FLOW_IMAGE_IO_OPENCV=1)
  list(APPEND _dl_private ${OpenCV_LIBS})
endif()

d3flow_add_library(NAME d3flow_dataloader SOURCES ${_dl_sources} DEPS ${_dl_deps} PRIVATE_DEPS ${_dl_private})
target_include_directories(d3flow_dataloader PRIVATE ${HDF5_C_INCLUDE_DIRS} ${HDF5_INCLUDE_DIRS})
target_compile_definitions(d3flow_dataloader PRIVATE ${HDF5_C_DEFINITIONS} ${HDF5_DEFINITIONS})
target_include_directories(d3flow_dataloader SYSTEM PRIVATE ${D3FLOW_STB_INCLUDE_DIR})
if(D3FLOW_WITH_OPENCV)
  target_include_directories(d3flow_dataloader PRIVATE ${OpenCV_INCLUDE_DIRS})
  # Users (cli, tests) see which parts exist.
  target_compile_definitions(d3flow_dataloader PUBLIC D3FLOW_DATALOADER_HAS_OPENCV=1)
  if(_dl_saliency)
    target_compile_definitions(d3flow_dataloader PRIVATE D3FLOW_DATALOADER_HAS_SALIENCY=1)
  endif()
else()
  message(STATUS "dataloader: no OpenCV: image codec stb_image + zlib PNG writer (${D3FLOW_STB_INCLUDE_DIR})")
endif()

# The "dino" prior-mask provider (torch, core/dino): a library of its own so d3flow_dataloader stays torch-free.
if(TARGET d3flow_dino)
  d3flow_add_library(NAME d3flow_dino_prior TORCH SOURCES dino_prior.cc DEPS d3flow_dataloader d3flow_dino)
endif()
