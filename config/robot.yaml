# The real patrol robot: reference_node + controller_node + serial_bridge_node.
# On the robot laptop:  ros2 launch chaos_patrol robot.launch.py
# Doubles must be written with a decimal point (1.0, not 1). Every value is range-checked.
reference_node:
  ros__parameters:
    key_file: ''                  # set to your key (chaos_patrol_keygen ~/.config/chaos_patrol/patrol.key)
    allow_insecure_key_permissions: false
    publish_rate_hz: 20.0
    preview_horizon_s: 1.0
    preview_step_s: 0.02
    frame_id: odom
    reference:
      systems: [hyper_lorenz, hyper_chen]
      switching_signal: '1.1'
      mode_thresholds: [-10.0, 0.0, 10.0]
      mode_x_signals: ['1.4', '2.3', '2.2', '2.1']
      mode_y_signals: ['2.1', '1.3', '2.3', '2.2']
      switching_period_s: 5.0
      switching: bumpless
      area_width_m: 4.0           # measure your patrol area; its corner is the odom origin
      area_height_m: 3.0
      margin_m: 0.5
      max_speed_mps: 0.08
      speed_cap_mps: 0.15
      start_x_m: 0.5              # where the robot stands when it starts (odom origin offset)
      start_y_m: 0.5

controller_node:
  ros__parameters:
    rate_hz: 20.0                 # the 9600-baud link carries 20 commands/s (docs/protocol.md)
    preview_s: 0.6
    odom_timeout_s: 0.4
    reference_timeout_s: 0.5
    use_stamped_cmd_vel: true
    control:
      controller: kanayama
      limits:
        v_max_mps: 0.15
        w_max_rps: 1.5
        a_max_mps2: 0.3
        alpha_max_rps2: 3.0
        wheel_speed_max_mps: 0.2
        half_track_m: 0.09
