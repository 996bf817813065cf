# core: geometry, ops, net, ba, slam, losses (one library per concept).
add_subdirectory(geometry)
set(D3FLOW_CORE_PARTS "ops;net;ba;slam;losses;dino" CACHE STRING "core parts above geometry to build")
foreach(_sub ${D3FLOW_CORE_PARTS})
  add_subdirectory(${_sub})
endforeach()
