image: office.pgm
mode: trinary
resolution: 0.05
origin: [-0.1, -0.1, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.25
targets:
- {name: west_entrance, x: 0.6, y: 10.0, kind: door}
- {name: east_entrance, x: 29.4, y: 10.0, kind: door}
- {name: server_room, x: 26.6, y: 7.0, kind: asset}
- {name: office_1_desk, x: 4.0, y: 5.8, kind: asset}
- {name: office_3_door, x: 13.8, y: 8.3, kind: door}
- {name: office_6_desk, x: 2.0, y: 16.3, kind: asset}
- {name: office_8_door, x: 15.6, y: 11.7, kind: door}
- {name: office_10_safe, x: 28.5, y: 14.0, kind: asset}
