# evaluator tests: trajectory IO, association, alignment + APE/RPE (ape_rpe), evo's reference values on real data.
if(TARGET d3flow_evaluator)
  foreach(_t trajectory association ape_rpe reference_values)
    d3flow_add_test(NAME evaluator/${_t}_test SOURCES ${_t}_test.cc DEPS d3flow_evaluator)
  endforeach()
endif()
# Charts with axes (OpenCV builds): ticks by hand, pixels where the layout says, loss figures read back.
if(TARGET d3flow_chart)
  d3flow_add_test(NAME evaluator/chart_test SOURCES chart_test.cc DEPS d3flow_chart)
endif()
# The CLI as a user runs it (`d3flow eval --traj/--gt`, `d3flow plot-loss`).
if(TARGET d3flow AND TARGET d3flow_chart)
  d3flow_add_test(NAME evaluator/eval_cli_test SOURCES eval_cli_test.cc TIMEOUT 120
                  DEFINES D3FLOW_BIN="$<TARGET_FILE:d3flow>")
  add_dependencies(evaluator_eval_cli_test d3flow)
endif()
