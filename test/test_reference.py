"""The multi-switching reference: switching rules, area, speed, keys, preview."""

import dataclasses

import numpy as np
import pytest

from chaos_patrol import keys
from chaos_patrol.config import ConfigError, build
from chaos_patrol.reference import ReferenceBuffer, ReferenceConfig, SecureReference

EXAMPLE1 = dict(systems=['hyper_lorenz'], switching_signal='1.1', mode_thresholds=[0.0],
                mode_x_signals=['1.4', '1.3'], mode_y_signals=['1.3', '1.4'])
EXAMPLE2 = dict(systems=['hyper_lorenz', 'hyper_chen'], switching_signal='1.1',
                mode_thresholds=[-10.0, 0.0, 10.0],
                mode_x_signals=['1.4', '2.3', '2.2', '2.1'],
                mode_y_signals=['2.1', '1.3', '2.3', '2.2'])
KEY_A = bytes(range(32))
KEY_B = bytes(range(1, 33))


def example1_rule(value):
    """The paper's Example 1: zeta_11 > 0 -> zeta_13, else zeta_14 (mode index here)."""
    return 1 if value > 0 else 0


def example2_rule(value):
    """The paper's Example 2 thresholds, written out independently of searchsorted."""
    if value > 10:
        return 3
    if value > 0:
        return 2
    if value > -10:
        return 1
    return 0


def _samples(cfg, key, duration):
    return SecureReference(cfg, key).advance(duration)


@pytest.mark.parametrize('mapping, rule', [(EXAMPLE1, example1_rule),
                                           (EXAMPLE2, example2_rule)])
def test_switching_rule_of_the_paper_examples(mapping, rule):
    cfg = build(ReferenceConfig, {**mapping, 'switching_period_s': 5.0, 'time_scale': 0.05})
    samples = _samples(cfg, KEY_A, 1000.0)
    per_switch = round(5.0 / cfg.sample_period_s)
    modes_seen = set()
    for k, s in enumerate(samples):
        if k % per_switch == 0:
            assert s.mode == rule(s.switching_value), (k, s)
            modes_seen.add(s.mode)
        else:  # the mode only changes at switching instants
            assert s.mode == samples[k - 1].mode
            assert s.switching_value == samples[k - 1].switching_value
    assert modes_seen == set(range(cfg.n_modes))


@pytest.mark.parametrize('switching', ['jump', 'bumpless'])
@pytest.mark.parametrize('mapping', [EXAMPLE1, EXAMPLE2])
def test_path_stays_inside_the_area_minus_margin(mapping, switching):
    cfg = build(ReferenceConfig, {**mapping, 'track': {'switching': switching},
                                  'area_width_m': 8.0,
                                  'area_height_m': 6.0, 'margin_m': 0.5, 'start_x_m': 1.0,
                                  'start_y_m': 1.0, 'time_scale': 0.05})
    _, xy, _ = SecureReference(cfg, KEY_A).trajectory(600.0)
    assert xy[:, 0].min() >= 0.5 - 1e-9 and xy[:, 0].max() <= 7.5 + 1e-9
    assert xy[:, 1].min() >= 0.5 - 1e-9 and xy[:, 1].max() <= 5.5 + 1e-9
    # and it uses the area rather than sitting in a corner
    assert np.ptp(xy[:, 0]) > 2.0 and np.ptp(xy[:, 1]) > 2.0


def test_bumpless_speed_respects_the_cap_and_jumps_only_at_switches():
    base = build(ReferenceConfig, {**EXAMPLE2, 'track': {'speed_cap_mps': 0.25}})
    gen = SecureReference(base, KEY_A)
    t, xy, mode = gen.trajectory(300.0)
    speed = np.hypot(*np.diff(xy, axis=0).T) / np.diff(t)
    assert speed.max() <= 0.25 + 1e-9
    # the automatic time scale keeps the typical speed at max_speed_mps
    assert np.quantile(speed, 0.5) <= base.max_speed_mps * 1.5

    jump = dataclasses.replace(base, track=dataclasses.replace(base.track, switching='jump'))
    t, xy, mode = SecureReference(jump, KEY_A).trajectory(300.0)
    speed = np.hypot(*np.diff(xy, axis=0).T) / np.diff(t)
    fast = np.nonzero(speed > 0.25 + 1e-9)[0] + 1
    assert len(fast) > 0
    switching_instants = t[fast] / 5.0
    np.testing.assert_allclose(switching_instants, np.round(switching_instants), atol=1e-9)
    assert np.all(mode[fast] != mode[fast - 1])


def test_same_key_same_path_other_key_other_path():
    cfg = build(ReferenceConfig, EXAMPLE2)
    _, a1, _ = SecureReference(cfg, KEY_A).trajectory(120.0)
    _, a2, _ = SecureReference(cfg, KEY_A).trajectory(120.0)
    _, b, _ = SecureReference(cfg, KEY_B).trajectory(120.0)
    np.testing.assert_array_equal(a1, a2)
    assert np.max(np.hypot(*(a1 - b).T)) > 0.5


def test_demo_key_is_used_without_a_key_and_is_public():
    assert len(keys.DEMO_KEY) == 32
    assert 'PUBLIC' in keys.DEMO_KEY_WARNING


def test_preview_buffer_agrees_with_the_offline_trajectory():
    cfg = build(ReferenceConfig, EXAMPLE1)
    t, xy, _ = SecureReference(cfg, KEY_A).trajectory(60.0)
    buf = ReferenceBuffer(SecureReference(cfg, KEY_A))
    for t0 in (0.0, 3.3, 17.0, 41.5):
        times, pts = buf.window(t0, 1.0, 0.02)
        assert times[0] == pytest.approx(t0) and times[-1] == pytest.approx(t0 + 1.0)
        expect = np.column_stack([np.interp(times, t, xy[:, 0]), np.interp(times, t, xy[:, 1])])
        np.testing.assert_allclose(pts, expect, atol=1e-12)


def test_preview_buffer_memory_stays_bounded():
    buf = ReferenceBuffer(SecureReference(build(ReferenceConfig, EXAMPLE1), KEY_A))
    for k in range(3000):
        buf.window(k * 0.1, 1.0, 0.02)
    assert len(buf._t) < 200


@pytest.mark.parametrize('changes, message', [
    ({'mode_thresholds': [1.0, 0.0]}, 'mode_thresholds'),
    ({'mode_x_signals': ['1.1']}, 'mode_x_signals'),
    ({'switching_signal': '3.1'}, 'system 3 does not exist'),
    ({'switching_signal': '1.9'}, 'states 1..4'),
    ({'switching_signal': 'x'}, 'system.state'),
    ({'systems': ['hyper_lorenz', 'nope']}, "systems"),
    ({'margin_m': 6.0}, 'margin_m'),
    ({'track': {'switching': 'smooth'}}, 'switching'),
    ({'track': {'speed_cap_mps': 0.05}}, 'speed_cap_mps'),
    ({'colour': 'red'}, 'unknown key'),
])
def test_bad_reference_config_is_rejected_by_name(changes, message):
    with pytest.raises(ConfigError, match=message):
        build(ReferenceConfig, {**EXAMPLE1, **changes}, 'reference')


def _secure_design(config_dir):
    from chaos_patrol.config import load_yaml, ros_section
    section = ros_section(load_yaml(config_dir / 'sim.yaml'), 'reference_node', '/robot1')
    return build(ReferenceConfig, section['reference'], 'reference')


def test_two_starts_with_one_key_are_as_unrelated_as_two_keys(config_dir):
    """Found 2: the same key gave the same path at every start (0.0 m apart over 120 s)."""
    cfg = _secure_design(config_dir)

    def path(key, nonce):
        return SecureReference(cfg, key, nonce).trajectory(120.0)[1]

    nonces = [bytes([i]) * keys.START_NONCE_BYTES for i in range(1, 5)]
    starts = [path(KEY_A, n) for n in nonces]
    others = [path(bytes([i]) * 32, b'') for i in range(1, 5)]

    def mean_separation(paths):
        return np.mean([np.mean(np.hypot(*(a - b).T))
                        for i, a in enumerate(paths) for b in paths[i + 1:]])

    same_key, two_keys = mean_separation(starts), mean_separation(others)
    assert same_key > 2.0                       # metres apart on average, in a 10 m room
    assert 0.6 < same_key / two_keys < 1.6
    np.testing.assert_array_equal(path(KEY_A, nonces[0]), starts[0])   # the nonce is all
    assert keys.start_key(KEY_A, b'') == KEY_A
    assert keys.new_start_nonce() != keys.new_start_nonce()


@pytest.mark.parametrize('changes', [dict(EXAMPLE1, track={'switching': 'jump'}),
                                     dict(EXAMPLE2, track={'switching': 'bumpless'}),
                                     dict(EXAMPLE2, guidance='waypoint'),
                                     dict(EXAMPLE2, guidance='mapped')])
def test_the_path_starts_where_the_robot_is(changes):
    """Found 2: the reference snapped back to the dock; it leaves from the given start now."""
    cfg = build(ReferenceConfig, changes)
    t, xy, _ = SecureReference(cfg, KEY_A, b'n', start=(7.25, 2.5)).trajectory(6.0)
    cap = max(cfg.track.speed_cap_mps, cfg.max_speed_mps) * cfg.sample_period_s + 1e-9
    assert np.hypot(*(xy[0] - (7.25, 2.5))) <= cap       # one sample step from the start
    step = np.hypot(*np.diff(xy[: int(4.9 / cfg.sample_period_s)], axis=0).T)
    assert step.max() <= cap
    with pytest.raises(ConfigError, match='start'):
        SecureReference(cfg, KEY_A, start=(float('nan'), 1.0))
