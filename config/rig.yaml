# Parameters of the simulated rig `bearing_rig` (acbb_ros/rig.py), all at their
# defaults: the paper's operating point (b218, 2000 rpm, Fx = Fy = 200 N,
# Fz = 1000 N) with the bundled fig14 outer-race spall.
#
#   bearing_rig --ros-args --params-file config/rig.yaml [-p name:=value ...]
#
# The top key must be the node name. Doubles are written with a decimal point
# (a YAML 50 for a double parameter is an error at start-up). Units are in the
# names where they are not SI; see PARAMETERS in acbb_ros/rig.py for ranges.
# Marked (dynamic): may be changed while the rig runs.
bearing_rig:
  ros__parameters:
    bearing: b218                  # bundled name or YAML path
    defect_enabled: true           # false: healthy bearing, no impacts
    defect: fig14                  # bundled name (config/defects/) or YAML path
    frame_id: bearing              # header.frame_id of `load`
    rate_hz: 100.0                 # speed and load messages [Hz]
    vibration_sample_rate_hz: 20000.0   # [Hz]
    vibration_block_size: 1000     # samples per `vibration` message (20 blocks/s)

    # Speed (dynamic): 'steady' at speed_rpm, or 'ramp' from ramp_start_rpm to
    # ramp_end_rpm over ramp_duration_s, then held. Signed.
    speed_profile: steady
    speed_rpm: 2000.0
    ramp_start_rpm: 500.0
    ramp_end_rpm: 3000.0
    ramp_duration_s: 10.0

    # Load on the inner ring, bearing frame, z along the axis (dynamic) [N, N m];
    # the whole load varies by +- load_variation (relative) over the period.
    force_x: 200.0
    force_y: 200.0
    force_z: 1000.0
    moment_x: 0.0
    moment_y: 0.0
    load_variation: 0.05
    load_variation_period_s: 10.0

    # Accelerometer signal (acbb_ros.vibration): impacts at BPFO ringing a
    # structural resonance, 1x unbalance, broadband noise.
    resonance_hz: 4000.0           # [Hz], below half the sample rate
    damping_ratio: 0.05            # [-]
    impulse_amplitude: 5.0         # ring-down amplitude [m/s^2]
    amplitude_jitter: 0.0          # relative rms impact-to-impact spread [-]
    slip_jitter: 0.01              # relative rms of each inter-impact interval [-]
    unbalance_amplitude: 0.2       # 1x amplitude at 2000 rpm [m/s^2], scales with speed^2
    noise_rms: 0.5                 # [m/s^2]
    seed: 1

    duration_s: 0.0                # [s]; 0 runs until SIGINT/SIGTERM
