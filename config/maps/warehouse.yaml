image: warehouse.pgm
mode: trinary
resolution: 0.05
origin: [-0.1, -0.1, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.25
targets:
- {name: dock_1, x: 8.0, y: 0.7, kind: door}
- {name: dock_2, x: 20.0, y: 0.7, kind: door}
- {name: dock_3, x: 32.0, y: 0.7, kind: door}
- {name: high_value_cage, x: 37.5, y: 12.0, kind: asset}
- {name: shelf_a3, x: 10.0, y: 11.4, kind: asset}
- {name: shelf_b5, x: 29.0, y: 18.6, kind: asset}
- {name: office_door, x: 1.0, y: 22.0, kind: door}
