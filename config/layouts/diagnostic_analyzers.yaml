# diagnostic_aggregator analyzers for bearing_monitor: one group per bearing, under
# "Bearings" (the node names its statuses "<namespace>/bearing_monitor: <part>",
# part = inputs, solver, signature, recording).
#   ros2 run diagnostic_aggregator aggregator_node --ros-args \
#       --params-file $(ros2 pkg prefix acbb_ros)/share/acbb_ros/config/layouts/diagnostic_analyzers.yaml
analyzers:
  ros__parameters:
    path: Bearings
    spindle_front:
      type: diagnostic_aggregator/GenericAnalyzer
      path: Spindle front
      startswith: ['/spindle/front/bearing_monitor']
      timeout: 5.0
    spindle_rear:
      type: diagnostic_aggregator/GenericAnalyzer
      path: Spindle rear
      startswith: ['/spindle/rear/bearing_monitor']
      timeout: 5.0
