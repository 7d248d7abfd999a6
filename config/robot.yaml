# The real patrol robot: reference_node + controller_node + serial_bridge_node.
# On the robot laptop:  ros2 launch chaos_patrol robot.launch.py
# Doubles must be written with a decimal point (1.0, not 1). Every value is range-checked.
# Values several nodes share (rcl applies /** to every node; a node ignores what it does not
# declare). Node blocks are /**/<node> so they apply under any namespace.
/**:
  ros__parameters:
    use_stamped_cmd_vel: true    # controller_node publishes, the base subscribes
    frame_prefix: ''             # e.g. robot1/ for several robots on one /tf
    map_frame_id: map            # the patrol area; shared by all robots, never prefixed
    odom_frame_id: odom
    base_frame_id: base_link
    allow_demo_keys: false       # the robot refuses the PUBLIC demo keys: set key_file and link_key_file

/**/reference_node:
  ros__parameters:
    key_file: ''                  # required (allow_demo_keys): chaos_patrol_keygen ~/.config/chaos_patrol/patrol.key
    allow_insecure_key_permissions: false
    publish_rate_hz: 20.0
    preview_horizon_s: 1.0
    preview_step_s: 0.02
    frame_id: map                # the patrol area (odom works without localisation)
    reference:
      systems: [hyper_lorenz, hyper_chen]
      switching_signal: '1.1'
      mode_thresholds: [-10.0, 0.0, 10.0]
      mode_x_signals: ['1.4', '2.3', '2.2', '2.1']
      mode_y_signals: ['2.1', '1.3', '2.3', '2.2']
      switching_period_s: 5.0
      # the tuned secure design of sim.yaml and docs/security.md (test_examples.py checks it),
      # with waypoint guidance in the measured rectangle (mapped guidance needs a map of your
      # building: docs/maps.md)
      guidance: waypoint
      mapping: quantile
      randomize_table: true
      randomize_thresholds: true
      chaos_step: 0.025
      track:
        switching: bumpless
        speed_cap_mps: 0.15
      waypoint:
        chaos_time_per_switch: 1.0
        min_distance_m: 1.0       # legs that fit the 4 x 3 m room
        max_distance_m: 3.0
        long_min_distance_m: 2.5
        long_max_distance_m: 5.0
      area_width_m: 4.0           # measure your patrol area; its corner is the map origin
      area_height_m: 3.0
      margin_m: 0.5
      max_speed_mps: 0.08
      start_x_m: 0.5              # where the robot stands when it starts (odom origin offset)
      start_y_m: 0.5

/**/controller_node:
  ros__parameters:
    rate_hz: 20.0                 # the 9600-baud link carries 20 commands/s (docs/protocol.md)
    preview_s: 0.6
    odom_timeout_s: 0.4
    reference_timeout_s: 0.5
    control:
      controller: t3fpc           # t3fpc (default), t2fpc, npc, kanayama, pure_pursuit
      patrol_area_m: [0.0, 0.0, 4.0, 3.0]   # = the reference area: the fuzzy inputs span it
      limits:
        v_max_mps: 0.15
        w_max_rps: 1.5
        a_max_mps2: 0.3
        alpha_max_rps2: 3.0
        wheel_speed_max_mps: 0.2
        half_track_m: 0.09

/**/serial_bridge_node:               # docs/serial.md (port, udev, emulator), docs/protocol.md
  ros__parameters:
    port: /dev/ttyUSB0            # prefer /dev/serial/by-id/usb-...; robot.launch.py port:=...
    baud: 9600
    link_key_file: ''             # chaos_patrol_keygen --link KEYFILE --eeprom IMAGE.hex; required (allow_demo_keys)
    command_rate_hz: 20.0         # 23-byte commands: 48 % of the 960 B/s downlink
    telemetry_rate_hz: 15.0       # 32-byte telemetry: 50 % of the uplink
    heartbeat_rate_hz: 2.0
    watchdog_s: 0.25              # MCU stops the motors 0.25 s after the last executed command
    link_timeout_s: 0.4
    reconnect_period_s: 0.5
    hello_retry_s: 0.5
    cmd_timeout_s: 0.3
    reject_linear_mps: 5.0
    reject_angular_rps: 20.0
    publish_tf: true
    initial_x_m: 0.5              # = reference start_x_m / start_y_m above
    initial_y_m: 0.5
    initial_yaw_rad: 0.0
    gyro_weight: 0.8
    gyro_bias_gain: 0.05
    ir_adc_ref_v: 5.0
    # Sharp GP2Y0A21 table; measure yours (voltage at each distance) and replace it
    ir_calibration_voltage_v: [2.3, 2.0252, 1.7173, 1.3702, 1.1398, 0.9758, 0.7577, 0.6192,
                               0.5236, 0.4535, 0.4]
    ir_calibration_distance_m: [0.10, 0.12, 0.15, 0.20, 0.25, 0.30, 0.40, 0.50, 0.60, 0.70,
                                0.80]
    ir_min_range_m: 0.10
    ir_max_range_m: 0.80
    drive:
      wheel_radius_m: 0.033
      half_track_m: 0.09
      steps_per_rev: 200
      microsteps: 8
      wheel_rate_max_rps: 6.0     # 0.2 m/s rim speed, = controller wheel_speed_max_mps
      wheel_accel_max_rps2: 20.0
    guard:
      enabled: true
      slowdown_distance_m: 0.40
      stop_distance_m: 0.15
      resume_margin_m: 0.05
      creep_speed_mps: 0.02
      cone_half_angle_rad: 0.8
      unknown_is_obstacle: true
