"""Loop-delay prediction (control/delay.py) against a finely integrated delayed unicycle."""

import math

import numpy as np
import pytest

from chaos_patrol.control.delay import (DeliveredMotionFit, LoopDelayEstimator,
                                        LoopDelayPredictor, MotionHistory, unicycle_arc)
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


def _heading_run(estimator, delay_s, lag_s=0.0, gain=1.0, noise=0.0, steps=1500,
                 constant=False, seed=3):
    """A unicycle's heading behind a dead time and a first-order lag; returns the estimates."""
    rng = np.random.default_rng(seed)
    t = DT * np.arange(steps)
    w = np.full(steps, 0.4) if constant else 0.8 * np.sin(0.7 * t) + 0.5 * np.sin(1.9 * t + 1)
    v = np.full(steps, 0.15) if constant else 0.15 + 0.05 * np.sin(0.5 * t)
    d = round(delay_s / DT)
    w_true = phi = 0.0
    out = []
    for k in range(steps):
        out.append(estimator.push([v[k], w[k]], phi + noise * rng.standard_normal()))
        w_cmd = gain * (w[k - d] if k >= d else 0.0)
        for _ in range(10):
            w_true += (w_cmd - w_true) * (DT / 10) / lag_s if lag_s > 0 else w_cmd - w_true
            phi += w_true * DT / 10
    return np.array(out)


@pytest.mark.parametrize('delay_s, lag_s, gain, noise, expected', [
    (0.1, 0.0, 1.0, 0.0, 0.1),          # a dead time, exactly
    (0.12, 0.03, 1.3, 0.01, 0.15),      # dead time + motor lag, a mismatched track, noise
    (0.0, 0.0, 1.0, 0.0, 0.0),          # no delay at all (below the 0.05 s prior)
])
def test_the_online_estimate_finds_the_delay_of_the_heading(delay_s, lag_s, gain, noise,
                                                            expected):
    estimates = _heading_run(LoopDelayEstimator(0.05, 0.25, DT), delay_s, lag_s, gain, noise)
    assert estimates[0] == 0.05
    assert abs(estimates[-1] - expected) <= 0.012
    assert np.all(np.abs(estimates[750:] - expected) <= 0.02)   # and stays there


def test_without_excitation_the_estimate_keeps_its_prior():
    estimates = _heading_run(LoopDelayEstimator(0.05, 0.25, DT), 0.15, noise=0.01,
                             constant=True)
    np.testing.assert_array_equal(estimates, 0.05)
    with pytest.raises(ValueError, match='period_s'):
        LoopDelayEstimator(0.05, 0.25, 0.0)
    with pytest.raises(ValueError, match='max_s'):
        LoopDelayEstimator(0.05, math.nan, DT)


def _weak_wheel_gain(k, half_track, radius_factor=1.0):
    """[v_d, w_d] = A [v, w] of a right wheel at efficiency k (closed form)."""
    return radius_factor * np.array([[(1 + k) / 2, half_track * (k - 1) / 2],
                                     [(k - 1) / (2 * half_track), (1 + k) / 2]])


@pytest.mark.parametrize('sigma', [0.0, 0.02])
def test_the_delivered_motion_fit_finds_a_weak_wheel_and_the_prediction_follows_it(sigma):
    """A unicycle whose velocities are A_true times the commands of 3 periods earlier: the fit
    recovers A_true (closed form of a weak wheel and a wrong radius), and the predictor with
    the fitted gain predicts the true pose 3 periods ahead, where the commanded velocities
    miss by the bias."""
    delay = 3
    a_true = _weak_wheel_gain(0.7, 0.08, 1.1)
    steps = 1500
    t = DT * np.arange(steps)
    cmds = np.column_stack([0.15 + 0.08 * np.sin(0.7 * t),
                            0.6 * np.sin(0.45 * t) + 0.3 * np.cos(1.3 * t)])
    rng = np.random.default_rng(3)
    fit = DeliveredMotionFit(DT, 0.25)
    predictor = LoopDelayPredictor(delay * DT, 0.25)
    pose = np.array([0.0, 0.0, 0.3])
    truth, predicted, commanded = [], [], []
    for n in range(steps):
        truth.append(pose.copy())
        predicted.append(predictor.predict(pose))
        gain, predictor.gain = predictor.gain, np.eye(2)
        commanded.append(predictor.predict(pose))
        predictor.gain = gain
        measured = pose + sigma * rng.normal(size=3) * [1.0, 1.0, 0.5]
        predictor.gain = fit.push(cmds[n], measured, delay * DT)
        predictor.push(cmds[n], DT)
        c = cmds[n - delay] if n >= delay else np.zeros(2)
        pose = np.array(unicycle_arc(*pose, *(a_true @ c), DT))
    np.testing.assert_allclose(fit.gain, a_true, rtol=0.015 + 3 * sigma, atol=0.002 + sigma)
    truth, predicted, commanded = map(np.array, (truth, predicted, commanded))
    late = slice(steps // 2, steps - delay)
    miss = np.abs(predicted[late] - truth[delay:][late]).max(axis=0)
    miss_cmd = np.abs(commanded[late] - truth[delay:][late]).max(axis=0)
    assert np.all(miss < 0.1 * miss_cmd + (1e-6 if sigma == 0.0 else 0.3 * miss_cmd)), \
        (miss, miss_cmd)


def test_the_delivered_motion_fit_stays_at_the_identity_on_a_nominal_robot():
    """Commands delivered as sent (a circle: one direction excited only): A stays I."""
    fit = DeliveredMotionFit(DT, 0.25)
    pose = np.array([1.0, 1.0, 0.0])
    for n in range(600):
        fit.push([0.18, 0.12], pose, 0.0)
        pose = np.array(unicycle_arc(*pose, 0.18, 0.12, DT))
    np.testing.assert_allclose(fit.gain, np.eye(2), atol=1e-6)
    fit.push([0.18, 0.12], [math.nan, 0.0, 0.0], 0.0)       # a gap restarts the window
    np.testing.assert_allclose(fit.gain, np.eye(2), atol=1e-6)
    fit.reset()
    np.testing.assert_array_equal(fit.gain, np.eye(2))
    for bad in (dict(period_s=0.0, max_delay_s=0.1), dict(period_s=DT, max_delay_s=-1.0)):
        with pytest.raises(ValueError, match=next(iter(k for k in bad if bad[k] <= 0.0))):
            DeliveredMotionFit(**bad)


def test_a_shared_record_gives_what_the_readers_find_on_their_own_records():
    """The estimator and the fit reading one MotionHistory (as the controller runs them)
    against each with its own record, over 1500 periods with gaps (the shared buffer moves
    to its front several times): the same estimates, costs and gains to the bit."""
    rng = np.random.default_rng(5)
    shared = MotionHistory(DT)
    est_s = LoopDelayEstimator(0.05, 0.25, DT, history=shared)
    fit_s = DeliveredMotionFit(DT, 0.25, history=shared)
    est_o, fit_o = LoopDelayEstimator(0.05, 0.25, DT), DeliveredMotionFit(DT, 0.25)
    a_true = _weak_wheel_gain(0.7, 0.08)
    pose, sent = np.array([0.0, 0.0, 3.0]), []
    moved = 0
    for n in range(1500):
        t = n * DT
        cmd = np.array([0.15 + 0.08 * np.sin(0.7 * t),
                        0.9 * np.sin(0.45 * t) + 0.5 * np.cos(1.9 * t)])
        measured = pose + 0.002 * rng.normal(size=3)
        if n % 211 == 100:
            measured[1] = math.nan                      # a gap
        shared.observe(measured)
        delay_s = est_s.update()
        gain = fit_s.update(delay_s)
        shared.push(cmd)
        assert est_o.push(cmd, measured[2] if np.all(np.isfinite(measured)) else None) \
            == delay_s
        np.testing.assert_array_equal(fit_o.push(cmd, measured, delay_s), gain)
        np.testing.assert_array_equal(est_o.costs, est_s.costs)
        moved += shared._newest == shared.n_sums - 1
        sent.append(cmd)
        c = sent[n - 5] if n >= 5 else np.zeros(2)
        pose = np.array(unicycle_arc(*pose, *(a_true @ c), DT))
    assert moved >= 3
    assert not np.allclose(fit_s.gain, np.eye(2), atol=0.05)    # the fit did move
    assert np.ptp(est_s.costs) > 0.0
    with pytest.raises(ValueError, match='period'):
        LoopDelayEstimator(0.05, 0.25, 2 * DT, history=shared)
    with pytest.raises(RuntimeError, match='recording'):
        DeliveredMotionFit(DT, 0.5, history=shared)


def test_the_compiled_least_squares_gives_the_numpy_residuals_to_the_bit():
    """LoopDelayEstimator with the compiled kernel (numba) against its numpy path, on a
    delayed, lagged, noisy heading: every period's residuals and estimate equal."""
    pytest.importorskip('numba', reason='the kernel is optional: numba is not installed')
    fast = LoopDelayEstimator(0.05, 0.25, DT)
    slow = LoopDelayEstimator(0.05, 0.25, DT, compiled=False)
    assert fast._kernel is not None and slow._kernel is None
    rng = np.random.default_rng(9)
    phi, sent = 0.4, []
    for n in range(900):
        w = 0.8 * math.sin(0.9 * n * DT) + 0.4 * math.sin(2.3 * n * DT)
        cmd = (0.2, w)
        heading = phi + 0.005 * rng.normal() if n % 173 != 90 else None
        assert fast.push(cmd, heading) == slow.push(cmd, heading)
        np.testing.assert_array_equal(fast.costs, slow.costs)
        sent.append(w)
        phi += DT * 1.2 * (sent[n - 6] if n >= 6 else 0.0)
    assert fast.estimate_s != 0.05 and np.ptp(fast.costs) > 0.0      # it found a delay
