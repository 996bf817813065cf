# evaluator tests: trajectory IO, association, metrics, and evo's reference values on real trajectories.
if(TARGET d3flow_evaluator)
  foreach(_t trajectory association metrics reference_values)
    d3flow_add_test(NAME evaluator/${_t}_test SOURCES ${_t}_test.cc DEPS d3flow_evaluator)
  endforeach()
endif()
