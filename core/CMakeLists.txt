# core: geometry, ops, net, ba, slam, losses (one library per concept).
add_subdirectory(geometry)
set(D3FLOW_CORE_PARTS "ops;net;ba;slam;losses;dino" CACHE STRING "core parts above geometry to build")
foreach(_sub ${D3FLOW_CORE_PARTS})
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${_sub}/CMakeLists.txt)
    add_subdirectory(${_sub})
  endif()
endforeach()
