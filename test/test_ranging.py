"""IR sensors: ray casting against walls and obstacles, REP 117 limits, Sharp curve."""

import math

import numpy as np
import pytest

from chaos_patrol.config import ConfigError, build
from chaos_patrol.ranging import (SENSOR_NAMES, IRArray, RangingConfig, sharp_distance,
                                  sharp_voltage)


def ir(**kw):
    return IRArray(build(RangingConfig, {'noise_m': 0.0, **kw}))


def test_front_sensors_see_the_wall_at_the_right_distance():
    # robot at x = 9.5 facing +x: front sensors mounted 0.08 m ahead -> wall 0.42 m away
    r = ir().ranges((9.5, 5.0, 0.0))
    front = [SENSOR_NAMES.index('front_left'), SENSOR_NAMES.index('front_right')]
    assert r[front] == pytest.approx([0.42, 0.42])
    others = [i for i in range(8) if i not in front]
    assert np.all(np.isinf(r[others]) & (r[others] > 0))


def test_rotated_robot_sees_the_wall_with_its_side_sensors():
    r = ir().ranges((5.0, 9.6, -math.pi / 2))  # facing -y: back to the y = 10 wall
    left = [SENSOR_NAMES.index('left_back'), SENSOR_NAMES.index('left_front')]
    back = [SENSOR_NAMES.index('back_left'), SENSOR_NAMES.index('back_right')]
    assert np.all(np.isinf(r[left]))
    assert r[back] == pytest.approx([0.32, 0.32])


def test_circle_and_box_obstacles_are_hit():
    r = ir(circle_obstacles=[5.0, 5.0, 0.5]).ranges((4.0, 5.0, 0.0))
    i = SENSOR_NAMES.index('front_left')
    expected = (5.0 - math.sqrt(0.5 ** 2 - 0.04 ** 2)) - 4.08
    assert r[i] == pytest.approx(expected)
    r = ir(box_obstacles=[4.5, 4.0, 5.0, 6.0]).ranges((4.0, 5.0, 0.0))
    assert r[i] == pytest.approx(0.42)


def test_too_close_is_minus_inf_and_too_far_is_plus_inf():
    r = ir().ranges((9.85, 5.0, 0.0))
    assert np.all(r[:2] == -np.inf)
    assert np.all(ir().ranges((5.0, 5.0, 0.3)) == np.inf)


def test_sharp_curve_is_inverted_by_the_calibration():
    d = np.linspace(0.1, 0.8, 30)
    v = sharp_voltage(d)
    assert v[0] == pytest.approx(2.3, rel=1e-3) and v[-1] == pytest.approx(0.4, rel=1e-3)
    np.testing.assert_allclose(sharp_distance(v), d, rtol=1e-12)


def test_bad_ranging_config_is_rejected():
    with pytest.raises(ConfigError, match='circle_obstacles'):
        build(RangingConfig, {'circle_obstacles': [1.0, 2.0]})
    with pytest.raises(ConfigError, match='min_range_m'):
        build(RangingConfig, {'min_range_m': 0.9})


def test_hit_points_lie_on_the_obstacle_the_rays_hit():
    from chaos_patrol.ranging import hit_points
    sensors = ir(area_width_m=20.0, area_height_m=20.0, circle_obstacles=[10.5, 10.3, 0.3])
    rng = np.random.default_rng(4)
    seen = 0
    for _ in range(40):
        pose = (10.0 + rng.uniform(-0.2, 0.2), 10.0 + rng.uniform(-0.2, 0.2),
                rng.uniform(-math.pi, math.pi))
        r = sensors.true_distances(pose)
        r = np.where(r > 0.8, np.inf, r)
        pts, idx = hit_points(r, pose)
        assert np.array_equal(idx, np.flatnonzero(np.isfinite(r)))
        on_circle = np.abs(np.hypot(pts[:, 0] - 10.5, pts[:, 1] - 10.3) - 0.3) < 1e-9
        on_wall = np.isclose(pts, 0.0).any(axis=1) | np.isclose(pts, 20.0).any(axis=1)
        assert np.all(on_circle | on_wall)
        seen += on_circle.sum()
    assert seen >= 10
    # nothing, too near and no reading give no point
    pts, idx = hit_points([np.inf, -np.inf, np.nan, 0.5, np.inf, np.inf, np.inf, np.inf])
    assert idx.tolist() == [3] and pts.shape == (1, 2)
    with pytest.raises(ValueError, match='ranges'):
        hit_points([1.0, 2.0])


def test_beam_segments_run_from_the_sensors_to_the_hits_or_the_max_range():
    from chaos_patrol.ranging import SENSOR_XY, SENSOR_YAWS, beam_segments, hit_points
    pose = (2.0, -1.0, 0.7)
    ranges = np.array([0.3, np.inf, -np.inf, np.nan, 0.55, np.inf, 0.1, 0.79])
    starts, ends, idx, hit = beam_segments(ranges, pose, 0.8)
    assert idx.tolist() == [0, 1, 4, 5, 6, 7]
    assert hit.tolist() == [True, False, True, False, True, True]
    # the hit ends are hit_points'; the starts are the mounts; every end is its range away
    pts, hit_idx = hit_points(ranges, pose)
    np.testing.assert_allclose(ends[hit], pts, atol=1e-12)
    assert idx[hit].tolist() == hit_idx.tolist()
    c, s = np.cos(0.7), np.sin(0.7)
    mounts = SENSOR_XY[idx] @ np.array([[c, s], [-s, c]]) + (2.0, -1.0)
    np.testing.assert_allclose(starts, mounts, atol=1e-12)
    length = np.where(np.isinf(ranges[idx]), 0.8, ranges[idx])
    np.testing.assert_allclose(np.hypot(*(ends - starts).T), length, atol=1e-12)
    heading = np.arctan2(*(ends - starts).T[::-1])
    np.testing.assert_allclose(np.cos(heading - 0.7 - SENSOR_YAWS[idx]), 1.0, atol=1e-12)
    # a per-sensor max range; without one +inf vouches for nothing
    _, ends2, idx2, _ = beam_segments(ranges, pose, np.linspace(0.5, 1.2, 8))
    assert idx2.tolist() == idx.tolist()
    assert beam_segments(ranges, pose)[2].tolist() == [0, 4, 6, 7]
