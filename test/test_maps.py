"""Patrol maps: map_server semantics, OccupancyGrid data, polygons, shipped maps, SLAM maps."""

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from chaos_patrol.config import ConfigError, build
from chaos_patrol.maps import (MapConfig, OccupancyMap, load_map, parse_polygon,
                               points_in_polygon, write_pgm)
from chaos_patrol.planning import PlanningGrid, shortcut

# one image row, grey levels with known occupancy 1 - p/255:
# 0 -> 1.0, 50 -> 0.80, 100 -> 0.61, 150 -> 0.41, 205 -> 0.196, 254 -> 0.004
ROOT = Path(__file__).resolve().parent.parent
ROW = np.array([0, 50, 100, 150, 205, 254], dtype=np.uint8)


def _write(tmp_path, grey, **meta):
    write_pgm(tmp_path / 'm.pgm', grey)
    doc = {'image': 'm.pgm', 'resolution': 0.1, 'origin': [0.0, 0.0, 0.0], **meta}
    (tmp_path / 'm.yaml').write_text(yaml.safe_dump(doc))
    return tmp_path / 'm.yaml'


@pytest.mark.parametrize('negate, mode, occ_th, free_th, expect', [
    # trinary: occ > 0.65 occupied, occ < 0.25 free, anything else unknown (= occupied)
    (0, 'trinary', 0.65, 0.25, [1, 1, 1, 1, 0, 0]),
    (0, 'trinary', 0.65, 0.196 + 0.01, [1, 1, 1, 1, 0, 0]),
    (0, 'trinary', 0.9, 0.3, [1, 1, 1, 1, 0, 0]),
    (0, 'trinary', 0.9, 0.5, [1, 1, 1, 0, 0, 0]),
    # negate: occ = p / 255 -> 0, 0.196, 0.39, 0.59, 0.80, 0.996
    (1, 'trinary', 0.65, 0.25, [0, 0, 1, 1, 1, 1]),
    # scale: in between -> cost rint(100 (occ - 0.25) / 0.4); lethal from 65: occ >= 0.51
    (0, 'scale', 0.65, 0.25, [1, 1, 1, 0, 0, 0]),
    # raw: the pixel is the cost; 65..100 lethal, > 100 unknown
    (0, 'raw', 0.65, 0.25, [0, 0, 1, 1, 1, 1]),
])
def test_map_server_thresholds_negate_and_modes(tmp_path, negate, mode, occ_th, free_th,
                                                expect):
    path = _write(tmp_path, ROW[None, :], negate=negate, mode=mode,
                  occupied_thresh=occ_th, free_thresh=free_th)
    m = load_map(path)
    np.testing.assert_array_equal(m.occupied[0], np.array(expect, dtype=bool))


def test_raw_mode_costs_below_65_are_free(tmp_path):
    grey = np.array([[0, 64, 65, 100, 101]], dtype=np.uint8)
    m = load_map(_write(tmp_path, grey, mode='raw'))
    np.testing.assert_array_equal(m.occupied[0], [False, False, True, True, True])


def test_image_rows_flip_and_origin_and_resolution_place_cells(tmp_path):
    # 3 rows x 4 cols; the image's top-left pixel is the map's highest row, first column
    grey = np.full((3, 4), 254, dtype=np.uint8)
    grey[0, 0] = 0
    m = load_map(_write(tmp_path, grey, resolution=0.5, origin=[-1.0, 2.0, 0.0]))
    assert m.shape == (3, 4) and m.occupied[2, 0] and m.occupied.sum() == 1
    # cell (row 2, col 0) spans x in [-1, -0.5], y in [3, 3.5]
    assert m.occupied_at(np.array([-0.75, 3.25]))
    assert not m.occupied_at(np.array([-0.25, 3.25]))
    assert m.occupied_at(np.array([5.0, 5.0]))          # outside the map counts as occupied
    assert m.bounds() == pytest.approx((-1.0, 2.0, 1.0, 3.5))


def test_origin_yaw_rotates_the_grid(tmp_path):
    grey = np.full((2, 4), 254, dtype=np.uint8)
    grey[1, 3] = 0   # bottom row, last column: u in [3, 4], v in [0, 1] cells
    m = load_map(_write(tmp_path, grey, resolution=1.0, origin=[1.0, 1.0, math.pi / 2]))
    # the grid's x axis points along map +y: that cell's centre (3.5, 0.5) is at (0.5, 4.5)
    assert m.occupied_at(np.array([0.5, 4.5]))
    assert not m.occupied_at(np.array([0.5, 1.5]))
    np.testing.assert_allclose(m.grid_to_world(m.world_to_grid([[0.3, 2.7]])), [[0.3, 2.7]])


def test_png_colour_and_alpha_like_map_server(tmp_path):
    from PIL import Image
    rgba = np.zeros((1, 3, 4), dtype=np.uint8)
    rgba[0, 0] = (254, 254, 254, 255)     # white, opaque: free
    rgba[0, 1] = (255, 0, 0, 255)         # mean 85: occ 0.67 -> occupied
    rgba[0, 2] = (254, 254, 254, 0)       # transparent white: mean with alpha 190 -> unknown
    Image.fromarray(rgba, 'RGBA').save(tmp_path / 'c.png')
    (tmp_path / 'c.yaml').write_text(yaml.safe_dump(
        {'image': 'c.png', 'resolution': 0.05, 'origin': [0.0, 0.0, 0.0]}))
    m = load_map(tmp_path / 'c.yaml')
    np.testing.assert_array_equal(m.occupied[0], [False, True, True])


def test_occupancy_grid_data_unknown_and_lethal_are_occupied():
    data = [0, -1, 100, 64, 65, 0]
    m = OccupancyMap.from_grid(3, 2, 0.1, (0.5, 0.5, 0.0), data)
    np.testing.assert_array_equal(m.occupied, [[False, True, True], [False, True, False]])
    np.testing.assert_array_equal(m.to_grid_data(), [0, 100, 100, 0, 100, 0])
    with pytest.raises(ConfigError, match='expected width x height'):
        OccupancyMap.from_grid(4, 2, 0.1, (0, 0, 0), data)


@pytest.mark.parametrize('meta, message', [
    ({'resolution': 0.0}, 'resolution'),
    ({'resolution': 'fine'}, 'resolution'),
    ({'origin': [0.0, 0.0]}, 'origin'),
    ({'mode': 'fuzzy'}, 'mode'),
    ({'negate': 2}, 'negate'),
    ({'occupied_thresh': 0.2, 'free_thresh': 0.3}, 'free_thresh'),
    ({'image': 'missing.pgm'}, 'not found'),
    ({'targets': [{'name': 'a', 'x': 1.0}]}, r'targets\[0\]'),
    ({'targets': [{'name': 'a', 'x': 1.0, 'y': 1.0, 'kind': 'car'}]}, 'kind'),
    ({'targets': [{'name': 'a', 'x': 1.0, 'y': 1.0}, {'name': 'a', 'x': 2.0, 'y': 1.0}]},
     'duplicate'),
])
def test_bad_map_files_are_rejected_by_key(tmp_path, meta, message):
    path = _write(tmp_path, ROW[None, :], **meta)
    with pytest.raises(ConfigError, match=message):
        load_map(path)


def test_polygons_parse_and_mark_keep_out_and_zones():
    square = parse_polygon('1,1; 3,1; 3,3; 1,3')
    pts = np.array([[2.0, 2.0], [0.5, 2.0], [2.9, 1.1], [3.5, 3.5]])
    np.testing.assert_array_equal(points_in_polygon(pts, square), [True, False, True, False])
    m = OccupancyMap.rectangle(5.0, 5.0, 0.1)
    out = m.with_polygons(keep_out=[square])
    assert out.occupied_at(np.array([2.0, 2.0])) and not out.occupied_at(np.array([4.0, 4.0]))
    zone = m.with_polygons(zones=[square])
    assert not zone.occupied_at(np.array([2.0, 2.0])) and zone.occupied_at(np.array([4.0, 4.0]))
    for bad in ('1,1; 2,2', '1,1; x,2; 3,3', '1 1 1; 2,2; 3,3'):
        with pytest.raises(ConfigError, match='polygon'):
            parse_polygon(bad)
    with pytest.raises(ConfigError, match=r'keep_out\[0\]'):
        build(MapConfig, {'keep_out': ['1,1; 2,2']}, 'map')


def test_footprint_touch_is_exact_against_dense_sampling():
    rng = np.random.default_rng(4)
    occ = rng.random((30, 30)) < 0.05
    m = OccupancyMap(occ, 0.1, (0.0, 0.0, 0.0))
    centres = m.cell_centres()[occ]
    for _ in range(300):
        p = rng.uniform(0.4, 2.6, 2)
        # brute force: nearest point of every occupied square
        lo = centres - 0.05
        d = np.hypot(*(np.clip(p, lo, lo + 0.1) - p).T)
        assert m.footprint_hits(p, 0.17) == bool((d < 0.17).any())


def test_shipped_maps_are_what_the_script_draws(tmp_path):
    subprocess.run([sys.executable, str(ROOT / 'scripts' / 'make_maps.py'), '--out',
                    str(tmp_path)], check=True, capture_output=True)
    for name in ('room', 'office', 'warehouse'):
        for ext in ('yaml', 'pgm'):
            shipped = (ROOT / 'config' / 'maps' / f'{name}.{ext}').read_bytes()
            assert (tmp_path / f'{name}.{ext}').read_bytes() == shipped, (name, ext)


@pytest.mark.parametrize('name, size, n_targets', [('room', (10, 10), 5),
                                                   ('office', (30, 20), 8),
                                                   ('warehouse', (40, 24), 7)])
def test_shipped_maps_have_reachable_targets_and_the_room_obstacle(name, size, n_targets):
    m = load_map(f'{name}.yaml')            # a shipped map by its name
    x0, y0, x1, y1 = m.bounds()
    assert (x1 - x0, y1 - y0) == pytest.approx((size[0] + 0.2, size[1] + 0.2))
    assert len(m.targets) == n_targets
    pg = PlanningGrid(m, 0.25, 0.1)
    home = pg.nearest_node((1.0, 10.0) if name == 'office' else (1.0, 1.5))
    for t in m.targets:
        node = pg.nearest_node((t.x, t.y), int(pg.component[home]), max_m=1.5)
        assert node >= 0, t
    if name == 'room':
        assert m.occupied_at(np.array([6.0, 4.0])) and m.occupied_at(np.array([6.25, 4.0]))
        assert not m.occupied_at(np.array([6.0, 4.4]))


def degrade(m: OccupancyMap, resolution: float, origin, rng) -> tuple[np.ndarray, dict]:
    """A SLAM-like image of ``m``: resampled, speckled, with grey unknown blobs.

    Returns the image (row 0 at the top, 254 free, 0 occupied, 205 unknown, with speckle)
    and the map_server keys that place it.
    """
    x0, y0, x1, y1 = m.bounds()
    cols = int((x1 - x0) / resolution)
    rows = int((y1 - y0) / resolution)
    v, u = np.mgrid[0:rows, 0:cols]
    pts = np.stack([x0 + (u + 0.5) * resolution, y0 + (v + 0.5) * resolution], axis=-1)
    occ = m.occupied_at(pts)
    grey = np.where(occ, 0, 254).astype(np.uint8)
    speckle = rng.random(grey.shape) < 1e-4
    grey[speckle & ~occ] = 0                       # isolated false hits in free space
    wall_noise = rng.random(grey.shape) < 0.3
    grey[wall_noise & occ] = 30                    # walls not quite black
    holes = rng.random(grey.shape) < 0.05
    grey[holes & occ] = 205                        # walls partly unseen
    for cx, cy in rng.uniform(0.0, 1.0, (8, 2)) * (cols, rows):
        # unseen room corners (never the corridor, y in [9, 11]): grey unknown
        cy = cy * 0.4 if cy < rows / 2 else rows - (rows - cy) * 0.4
        cx, cy = int(cx), int(cy)
        grey[max(0, cy - 20):cy + 20, max(0, cx - 20):cx + 20] = 205
    shift = np.array(origin) - np.array([x0, y0])
    return np.flipud(grey), {'resolution': resolution,
                             'origin': [float(origin[0]), float(origin[1]), 0.0],
                             'shift': shift}


def test_a_noisy_slam_map_loads_and_plans_where_it_should(tmp_path):
    office = load_map('office.yaml')
    rng = np.random.default_rng(7)
    origin = (-13.37, 4.2)
    grey, meta = degrade(office, 0.03, origin, rng)
    shift = meta.pop('shift')
    # saved inverted (negate: 1) as PNG, the way some SLAM tools write them
    from PIL import Image
    Image.fromarray(255 - grey).save(tmp_path / 'slam.png')
    (tmp_path / 'slam.yaml').write_text(yaml.safe_dump(
        {'image': 'slam.png', 'negate': 1, 'occupied_thresh': 0.65, 'free_thresh': 0.196,
         **meta}))
    m = load_map(tmp_path / 'slam.yaml')
    assert m.resolution == 0.03 and m.origin[:2] == origin
    pg = PlanningGrid(m, 0.25, 0.1)
    # from the west end of the corridor into office 8 (north) through its 0.8 m door
    start = np.array([1.0, 10.0]) + shift
    goal = np.array([15.0, 15.0]) + shift
    path = pg.plan(start, goal)
    assert path is not None
    legs = shortcut(pg, path)
    dense = np.vstack([a + np.linspace(0, 1, 50)[:, None] * (b - a)
                       for a, b in zip(legs[:-1], legs[1:])])
    inner = dense[5:-5]
    assert pg.clearance_at(inner).min() >= 0.25 - 1e-6
    assert not any(m.footprint_hits(p, 0.15) for p in inner[::5])
    # it went through the corridor and the door, not through a wall
    crossing = inner[np.argmin(np.abs(inner[:, 1] - (11.0 + shift[1])))]
    assert 15.2 + shift[0] < crossing[0] < 16.0 + shift[0]     # the door: x in [15.2, 16.0]


def test_a_public_slam_map_we_did_not_draw_loads_and_is_patrolled():
    """The TurtleBot3 world as Nav2's map_saver wrote it (test/data, Apache-2.0)."""
    from chaos_patrol.config import build
    from chaos_patrol.reference import ReferenceConfig, SecureReference
    m = load_map(ROOT / 'test' / 'data' / 'turtlebot3_world' / 'map.yaml')
    assert m.shape == (384, 384) and m.resolution == 0.05 and m.origin == (-10.0, -10.0, 0.0)
    # the comment line of the PGM header is skipped; grey (205) unknown is occupied
    assert m.occupied_at(np.array([-8.0, -8.0])) and not m.occupied_at(np.array([-2.0, -0.5]))
    assert m.occupied_at(np.array([0.0, 0.0])) or m.occupied_at(np.array([0.05, 0.05]))
    cfg = build(ReferenceConfig, {
        'systems': ['hyper_lorenz', 'hyper_chen'], 'mode_thresholds': [-10.0, 0.0, 10.0],
        'mode_x_signals': ['1.4', '2.3', '2.2', '2.1'],
        'mode_y_signals': ['2.1', '1.3', '2.3', '2.2'], 'mapping': 'quantile',
        'guidance': 'mapped', 'max_speed_mps': 0.2, 'chaos_step': 0.025,
        'waypoint': {'min_distance_m': 1.0, 'max_distance_m': 3.0, 'long_min_distance_m': 3.0,
                     'long_max_distance_m': 5.0},
        'mapped': {'lattice_m': 0.05, 'corner_radius_m': 0.4},
        'map': {'robot_radius_m': 0.105, 'clearance_m': 0.05}}, 'reference')
    gen = SecureReference(cfg, bytes(range(32)), start=(-2.0, -0.5, 0.0), grid=m)
    _, xy, _ = gen.trajectory(600.0)
    assert gen.guidance.planner.clearance_at(xy).min() >= 0.155 - 1e-6
    assert not any(m.footprint_hits(p, 0.105) for p in xy[::25])
    # it gets round the arena, between the pillars
    assert np.ptp(xy[:, 0]) > 3.5 and np.ptp(xy[:, 1]) > 3.0
    assert gen.guidance.status()['sharp_corners'] == 0
