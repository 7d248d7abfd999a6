# The simulated patrol on config/maps/warehouse.yaml (a 40 x 24 m warehouse: two blocks of shelf rows, 2 m aisles).
# Layer it on sim.yaml (scripts/dev.sh demo does this for the office by default):
#   scripts/dev.sh demo --params config/sim.yaml --params config/sim_warehouse.yaml
# The reference plans on the map and the simulated IR sensors see the same map.
/**/reference_node:
  ros__parameters:
    reference:
      map:
        yaml_file: warehouse.yaml
      mapped:
        lattice_m: 0.15          # no passage here is narrower than 2 m: a coarser lattice
        target_fraction: 0.9     # no coverage target here: 90 % of the legs go to targets,
        target_idle_fraction: 0.6  # drawn among the 60 % stalest with weights idle time ** 2
        target_idle_power: 2.0   # (docs/security.md, "The large maps")
      waypoint:                  # legs of 3-10 m (20 % of 10-30 m): the floor is larger
        min_distance_m: 3.0
        max_distance_m: 10.0
        long_min_distance_m: 10.0
        long_max_distance_m: 30.0

/**/sim_base_node:
  ros__parameters:
    initial_x_m: 1.0              # the dock
    initial_y_m: 1.5
    initial_yaw_rad: 0.0
    ranging:
      map_yaml: warehouse.yaml
