# The simulated patrol on config/maps/office.yaml (a 30 x 20 m office floor: ten offices off a 2 m corridor, 0.8 m doors).
# Layer it on sim.yaml (scripts/dev.sh demo does this for the office by default):
#   scripts/dev.sh demo --params config/sim.yaml --params config/sim_office.yaml
# The reference plans on the map and the simulated IR sensors see the same map.
/**/reference_node:
  ros__parameters:
    reference:
      map:
        yaml_file: office.yaml
      mapped:                    # no coverage target here: 90 % of the legs go to targets,
        target_fraction: 0.9     # drawn among the 60 % stalest with weights idle time ** 2
        target_idle_fraction: 0.6  # (docs/security.md, "The large maps")
        target_idle_power: 2.0
      waypoint:                  # legs of 3-10 m (20 % of 10-30 m): the floor is larger
        min_distance_m: 3.0
        max_distance_m: 10.0
        long_min_distance_m: 10.0
        long_max_distance_m: 30.0

/**/sim_base_node:
  ros__parameters:
    initial_x_m: 1.0              # the dock
    initial_y_m: 10.0
    initial_yaw_rad: 0.0
    ranging:
      map_yaml: office.yaml
