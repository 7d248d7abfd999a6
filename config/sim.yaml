# Simulated patrol: reference_node + controller_node + sim_base_node.
# Run: scripts/dev.sh demo            (venv, no ROS install needed)
#  or: ros2 launch chaos_patrol patrol_sim.launch.py
# Every value is checked at start-up and on runtime set; a bad one names the parameter and
# the allowed range. Doubles must be written with a decimal point (1.0, not 1).
# Values several nodes share (rcl applies /** to every node; a node ignores what it does not
# declare). Node blocks are /**/<node> so they apply under any namespace.
/**:
  ros__parameters:
    use_stamped_cmd_vel: true    # controller_node publishes, the base subscribes
    frame_prefix: ''             # e.g. robot1/ for several robots on one /tf
    map_frame_id: map            # the patrol area; shared by all robots, never prefixed
    odom_frame_id: odom
    base_frame_id: base_link

/**/reference_node:
  ros__parameters:
    key_file: ''                 # empty = public demo key (a loud warning); see README
    publish_rate_hz: 20.0
    preview_horizon_s: 1.0
    preview_step_s: 0.02
    frame_id: map                # the patrol area (odom works without localisation)
    reference:
      # The secure patrol design of docs/security.md: two hyperchaotic systems, chaotically
      # switched every 5 s; the active mode's signals pick the next waypoint among the least
      # recently visited reachable cells of the map or, for a share of the legs, a point near
      # one of the map's targets; the legs are planned around the obstacles and rounded into
      # arcs (mapped guidance, docs/maps.md).
      # config/example1.yaml and example2.yaml give the paper's signal-tracking examples.
      systems: [hyper_lorenz, hyper_chen]
      switching_signal: '1.1'
      mode_thresholds: [-10.0, 0.0, 10.0]
      mode_x_signals: ['1.4', '2.3', '2.2', '2.1']
      mode_y_signals: ['2.1', '1.3', '2.3', '2.2']
      switching_period_s: 5.0
      guidance: mapped
      mapping: quantile
      randomize_table: true
      randomize_thresholds: true
      chaos_step: 0.025
      area_width_m: 10.0         # the rectangle of track/waypoint guidance (examples)
      area_height_m: 10.0
      margin_m: 0.6
      max_speed_mps: 0.2
      start_x_m: 1.0
      start_y_m: 1.0
      track:
        switching: bumpless
        speed_cap_mps: 0.25
      waypoint:
        chaos_time_per_switch: 1.0
        min_distance_m: 2.0
        max_distance_m: 6.0
      mapped:
        corner_radius_m: 0.6
        turn_rate_max_rps: 1.0   # half the controller's w_max_rps
        accel_max_mps2: 0.3      # half the controller's a_max_mps2
        target_fraction: 0.3     # 30 % of the legs go to a map target (docs/security.md)
        target_idle_fraction: 0.6  # among the 60 % of targets longest unvisited
        target_radius_m: 1.0
      map:
        yaml_file: room.yaml     # config/maps/room.yaml: the 10 x 10 m room, obstacle at (6, 4)
        robot_radius_m: 0.15
        clearance_m: 0.1

/**/controller_node:
  ros__parameters:
    rate_hz: 50.0
    preview_s: 0.6
    odom_timeout_s: 0.25
    reference_timeout_s: 0.5
    control:
      controller: t3fpc           # t3fpc (default), t2fpc, npc, kanayama, pure_pursuit
      patrol_area_m: [0.0, 0.0, 10.0, 10.0]   # = the reference area: the fuzzy inputs span it
      limits:
        v_max_mps: 0.3
        w_max_rps: 2.0
        a_max_mps2: 0.6
        alpha_max_rps2: 4.0
        wheel_speed_max_mps: 0.4
        half_track_m: 0.09

/**/sim_base_node:
  ros__parameters:
    rate_hz: 100.0
    odom_rate_hz: 50.0
    ir_rate_hz: 20.0
    cmd_timeout_s: 0.3
    initial_x_m: 1.0
    initial_y_m: 1.0
    initial_yaw_rad: 0.0
    seed: 1
    robot:
      wheel_radius_m: 0.033
      half_track_m: 0.09
      mass_kg: 1.5
      inertia_kgm2: 0.01
      com_offset_m: 0.01
      delay_s: 0.02
      fault_wheel: none
      position_noise_m: 0.003
    ranging:
      map_yaml: room.yaml        # the world the IR sensors see and the robot can hit
      footprint_radius_m: 0.12
    guard:
      enabled: true
      slowdown_distance_m: 0.4
      stop_distance_m: 0.15
