# core: geometry, ops, net, ba, slam, losses (one library per concept).
add_subdirectory(geometry)
foreach(_sub ops net ba slam losses)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${_sub}/CMakeLists.txt)
    add_subdirectory(${_sub})
  endif()
endforeach()
