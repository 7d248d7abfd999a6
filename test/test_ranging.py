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
