image: room.pgm
mode: trinary
resolution: 0.05
origin: [-0.1, -0.1, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.25
targets:
- {name: door, x: 5.0, y: 0.5, kind: door}
- {name: safe, x: 6.0, y: 4.8, kind: asset}
- {name: desk, x: 2.0, y: 8.0, kind: asset}
- {name: cabinet, x: 8.6, y: 8.6, kind: asset}
- {name: window, x: 9.4, y: 2.0, kind: door}
