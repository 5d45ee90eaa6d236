# bearing_monitor parameters (ros2 run acbb_ros bearing_monitor --ros-args --params-file config/monitor.yaml).
# "/**" applies to the node under any namespace, so one file serves /spindle/front, /spindle/rear ...
# Units are in the names; doubles are written with a decimal point (rclpy rejects 50 for a double).
/**:
  ros__parameters:
    bearing: b218                  # bundled name (b218, rpf7039, fag_b7014ac) or a YAML path
    defect_enabled: true
    defect:                        # the paper's Figure 14 case (config/defects/fig14.yaml)
      center_azimuth_deg: 270.0
      axial_width_mm: 3.0
      angular_length_deg: 4.0
      depth_mm: 0.05
      offset_mm: 0.0
      deflection_deg: 0.0
    model:                         # modelling options, docs/model.md §12 defaults
      gyro_sign: 1
      include_zp: true
      hertz: exact
      drop_law: flat_sagitta
      drop_direction: radial
    rate_hz: 100.0
    cycle_trigger: timer           # timer: every cycle; load: on each new load message
    input_timeout_s: 0.5
    frame_id: bearing
    accept_empty_frame_id: true    # a load with an empty frame_id is in frame_id (warned once)
    static_load:                   # no load topic: this load in every cycle (cycle_trigger timer)
      enabled: false
      force_x_n: 0.0
      force_y_n: 0.0
      force_z_n: 0.0
      moment_x_nm: 0.0
      moment_y_nm: 0.0
    speed_joint: ''                # non-empty: speed = this joint's velocity on joint_states
    vibration_type: float64        # float64 / float32: std_msgs/Float64MultiArray / Float32...
    vibration_sample_rate_hz: 20000.0
    max_speed_rpm: 20000.0
    max_force_n: 1000000.0
    max_moment_nm: 10000.0
    signature:
      speed_tolerance: 0.02
      load_tolerance: 0.05
    diagnosis:                     # measured vibration against the prediction
      enabled: true
      window_s: 1.0
      period_s: 1.0
    recording:
      enabled: false
      directory: ''
      topics: [speed, load, vibration, ball_states, stiffness, displacement, signature, fault, /diagnostics]
      max_bytes: 0
      max_duration_s: 0.0
    hardware_id: ''               # the asset, e.g. "spindle 3 front" (empty: the namespace)
    diagnostics:
      period_s: 1.0                # /diagnostics period
      expected_rate:               # expected input rates (0: not checked); WARN when off
        speed_hz: 100.0
        load_hz: 100.0
        vibration_hz: 20.0         # blocks per second (20 kHz in blocks of 1000)
      rate_tolerance: 0.2          # relative difference that WARNs
    foxglove:                      # Foxglove WebSocket server (pip install ".[foxglove]")
      enabled: false
      host: 127.0.0.1              # 0.0.0.0 to serve other machines
      port: 8765
