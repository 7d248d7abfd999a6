"""The progress governor: closed-form lags, hold and release, and sampling a ReferenceBuffer."""

import numpy as np
import pytest

from chaos_patrol.config import ConfigError, build
from chaos_patrol.governor import GovernorConfig, ProgressGovernor, buffer_path, progress_lag
from chaos_patrol.reference import ReferenceBuffer, ReferenceConfig, SecureReference

DT = 0.02
SPEED = 0.2


def line(times):
    """A straight path at SPEED along x that starts at the origin at s = 0."""
    t = np.maximum(np.asarray(times, dtype=float), 0.0)
    return np.column_stack([SPEED * t, np.zeros_like(t)])


def run(governor, robot_speed, duration_s, start_x=0.0):
    """A robot driving along the line at ``robot_speed`` but never past the reference."""
    x = start_x
    for _ in range(int(round(duration_s / DT))):
        governor.observe([x, 0.0], line(governor.search_times()))
        governor.advance(DT)
        x = min(x + robot_speed * DT, SPEED * governor.path_time_s)
    return x


def test_a_robot_on_the_reference_keeps_full_speed():
    gov = ProgressGovernor()
    for k in range(500):
        s = gov.path_time_s
        assert gov.observe(line([s])[0], line(gov.search_times())) == 1.0
        gov.advance(DT)
    assert gov.rate == 1.0
    assert gov.path_time_s == pytest.approx(500 * DT)
    np.testing.assert_allclose(gov.preview_times(4, DT), gov.path_time_s + DT * np.arange(4))


@pytest.mark.parametrize('fraction', [0.5, 0.7, 0.9])
def test_a_slow_robot_settles_at_the_closed_form_lag(fraction):
    config = GovernorConfig(lag_free_s=0.3, lag_gain_per_s=2.0, search_step_s=0.01)
    gov = ProgressGovernor(config)
    run(gov, fraction * SPEED, 60.0)
    # steady state: ds/dt = fraction = 1 - gain (lag - free)
    expected = config.lag_free_s + (1.0 - fraction) / config.lag_gain_per_s
    assert gov.rate == pytest.approx(fraction, abs=0.03)
    assert gov.lag_s == pytest.approx(expected, abs=2 * config.search_step_s)


def test_hold_stops_the_reference_within_the_slew_limit_and_release_resumes():
    config = GovernorConfig(rate_slew_per_s=0.5)
    gov = ProgressGovernor(config)
    run(gov, SPEED, 5.0)
    s_hold = gov.path_time_s
    gov.hold()
    rates = []
    for _ in range(int(4.0 / DT)):
        gov.observe(line([gov.path_time_s])[0], line(gov.search_times()))
        gov.advance(DT)
        rates.append(gov.rate)
    assert np.all(np.abs(np.diff([1.0, *rates])) <= config.rate_slew_per_s * DT + 1e-12)
    assert gov.rate == 0.0
    # braking from rate 1 at slew a: path time covered = 1 / (2 a)
    assert gov.path_time_s - s_hold == pytest.approx(1.0 / (2 * config.rate_slew_per_s),
                                                     abs=DT)
    np.testing.assert_allclose(gov.preview_times(3, DT), gov.path_time_s)
    gov.release()
    run(gov, SPEED, 3.0, start_x=SPEED * gov.path_time_s)
    assert gov.rate == 1.0


def test_a_missing_measurement_slows_the_reference():
    gov = ProgressGovernor()
    assert gov.observe(None, line(gov.search_times())) == 0.0
    assert gov.observe([np.nan, 0.0], line(gov.search_times())) == 0.0
    gov.advance(DT)
    assert gov.rate < 1.0


def test_a_standing_reference_gives_no_lag():
    times = np.linspace(0.0, 3.0, 151)
    points = np.zeros((151, 2))
    assert progress_lag(times, points, np.array([0.05, 0.0])) == 0.0
    # a path that stood still, then moved: the robot at the stop point lags by the motion
    points[100:] = np.column_stack([np.linspace(0.0, 1.0, 51), np.zeros(51)])
    assert progress_lag(times, points, np.array([0.0, 0.01])) == pytest.approx(1.0)


def test_disabled_is_the_patrol_clock():
    gov = ProgressGovernor(GovernorConfig(enabled=False))
    for _ in range(100):
        gov.observe([50.0, 50.0], line(gov.search_times()))
        gov.advance(DT)
    assert gov.path_time_s == pytest.approx(100 * DT)
    assert gov.rate == 1.0


def test_bad_input_is_refused_with_its_name():
    with pytest.raises(ConfigError, match='search_step_s'):
        build(GovernorConfig, {'search_back_s': 0.1, 'search_step_s': 0.5})
    with pytest.raises(ConfigError, match='lag_gain_per_s'):
        build(GovernorConfig, {'lag_gain_per_s': -1.0})
    gov = ProgressGovernor()
    with pytest.raises(ValueError, match='search_points'):
        gov.observe([0.0, 0.0], np.zeros((3, 2)))
    with pytest.raises(ValueError, match='path_time_s'):
        gov.reset(float('nan'))


def test_buffer_path_samples_the_reference_at_the_governor_times():
    config = build(ReferenceConfig, {'track': {'switching': 'bumpless'}})
    gen = SecureReference(config, bytes(32))
    t, xy, _ = SecureReference(config, bytes(32)).trajectory(12.0)
    buffer = ReferenceBuffer(gen, keep_s=4.0)
    gov = ProgressGovernor(GovernorConfig(search_back_s=3.0, search_step_s=0.05))
    for s in (0.0, 2.0, 5.0, 7.5):
        gov.reset(s)
        gov.rate = 0.6
        for times in (gov.search_times(), gov.preview_times(11, DT)):
            expected = np.column_stack([np.interp(times, t, xy[:, 0]),
                                        np.interp(times, t, xy[:, 1])])
            np.testing.assert_allclose(buffer_path(buffer, times), expected, atol=1e-9)
    gov.rate = 0.0
    pts = buffer_path(buffer, gov.preview_times(5, DT))
    assert pts.shape == (5, 2) and np.all(pts == pts[0])
