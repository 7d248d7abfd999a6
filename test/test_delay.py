"""Loop-delay prediction (control/delay.py) against a finely integrated delayed unicycle."""

import math

import numpy as np
import pytest

from chaos_patrol.control.delay import LoopDelayPredictor, unicycle_arc
from chaos_patrol.control.fpc import shift_preview

DT = 0.02


def euler(pose, v, w, t, n=2000):
    """The unicycle integrated with n small Euler steps (the independent answer)."""
    x, y, phi = pose
    h = t / n
    for _ in range(n):
        x += h * v * math.cos(phi)
        y += h * v * math.sin(phi)
        phi += h * w
    return np.array([x, y, phi])


@pytest.mark.parametrize('v, w', [(0.2, 0.0), (0.15, 1.3), (-0.1, -0.7), (0.0, 2.0)])
def test_the_arc_is_the_unicycle_motion(v, w):
    start = (1.0, -2.0, 0.4)
    np.testing.assert_allclose(unicycle_arc(*start, v, w, 0.37), euler(start, v, w, 0.37),
                               atol=1e-5)


@pytest.mark.parametrize('delay_s', [0.0, 0.04, 0.05, 0.13])
def test_the_prediction_is_the_pose_of_a_robot_behind_a_dead_time(delay_s):
    """A unicycle whose wheels see each command delay_s late: predicted == true pose later."""
    rng = np.random.default_rng(7)
    steps = 60
    cmds = np.column_stack([rng.uniform(-0.3, 0.3, steps), rng.uniform(-2.0, 2.0, steps)])
    fine = 100                                  # sub-steps per control period
    h = DT / fine

    def command_at(s):                          # what the wheels do at time s
        k = math.floor((s - delay_s) / DT + 1e-9)
        return cmds[k] if 0 <= k < steps else np.zeros(2)

    n_total = (steps + 10) * fine
    truth = np.empty((n_total + 1, 3))
    truth[0] = (0.5, 0.5, 0.2)
    for i in range(n_total):
        v, w = command_at((i + 0.5) * h)
        truth[i + 1] = unicycle_arc(*truth[i], v, w, h)
    predictor = LoopDelayPredictor(delay_s)
    lag = round(delay_s / h)
    for k in range(steps):
        got = predictor.predict(truth[k * fine])
        np.testing.assert_allclose(got, truth[k * fine + lag], atol=1e-9)
        predictor.push(cmds[k], DT)


def test_reset_forgets_the_commands_and_bad_values_are_refused():
    predictor = LoopDelayPredictor(0.1)
    for _ in range(10):
        predictor.push([0.2, 0.5], DT)
    assert not np.allclose(predictor.predict([0.0, 0.0, 0.0]), 0.0)
    predictor.reset()
    np.testing.assert_array_equal(predictor.predict([1.0, 2.0, 3.0]), [1.0, 2.0, 3.0])
    predictor.push([math.nan, 1.0], DT)          # a non-finite command counts as a stop
    np.testing.assert_array_equal(predictor.predict([1.0, 2.0, 3.0]), [1.0, 2.0, 3.0])
    for bad in (-0.1, math.nan, math.inf):
        with pytest.raises(ValueError, match='delay_s'):
            LoopDelayPredictor(bad)


def test_the_shifted_preview_interpolates_and_holds_the_last_row():
    ramp = np.column_stack([np.arange(10.0), 2.0 * np.arange(10.0)])
    out = shift_preview(ramp, 2.5, 9)
    np.testing.assert_allclose(out[:7, 0], np.arange(7) + 2.5)
    np.testing.assert_allclose(out[:7, 1], 2.0 * (np.arange(7) + 2.5))
    np.testing.assert_array_equal(out[7:], ramp[[9, 9]])
    np.testing.assert_array_equal(shift_preview(ramp, 0.0, 4), ramp[:4])
