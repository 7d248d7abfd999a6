"""Intruders and capture probabilities on tracks whose answer is known independently."""

import math
from pathlib import Path

import numpy as np
import pytest

from chaos_patrol.config import ConfigError, build
from chaos_patrol.evaluation import baselines as bl
from chaos_patrol.evaluation import intruders as itr
from chaos_patrol.evaluation import observers as obs
from chaos_patrol.evaluation import security as sec

CFG = itr.IntrusionConfig()


def _attack(cfg, t, xy, targets, library=(), seed=0):
    """Watch a track as the intruders do, plan their attacks and score them on the truth."""
    rng = np.random.default_rng(seed)

    def seen(tt, pp):
        t_obs, _, z = obs.observe(tt, pp, cfg.observation_period_s, cfg.noise_m, rng)
        return itr.watch(t_obs, z, targets, cfg.radius_m, 0.2, cfg.memory_s)

    attack = itr.plan_attacks(cfg, seen(t, xy), [seen(*tr) for tr in library],
                              0.5 * float(t[-1]), float(t[-1]))
    return itr.capture_probabilities(cfg, t, xy, targets, attack)


def _circle(period_s, radius_m, duration_s, dt=0.1):
    """A robot on a circle about (5, 5) at constant speed, starting at angle 0."""
    t = np.arange(0.0, duration_s + 0.5 * dt, dt)
    a = 2 * np.pi * t / period_s
    return t, np.column_stack([5 + radius_m * np.cos(a), 5 + radius_m * np.sin(a)])


def test_caught_agrees_with_a_loop_over_every_attack():
    rng = np.random.default_rng(4)
    t = np.arange(0.0, 200.0, 0.5)
    xy = np.cumsum(rng.normal(0.0, 0.3, (len(t), 2)), axis=0)
    targets = np.array([[0.0, 0.0], [2.0, -1.0], [-3.0, 3.0]])
    starts = np.arange(0.0, 150.0, 1.5)
    got = itr.caught(t, xy, targets, 1.0, starts, 20.0)
    for k, c in enumerate(targets):
        for j, s in enumerate(starts):
            inside = (t >= s) & (t <= s + 20.0)
            want = bool(np.any(np.hypot(*(xy[inside] - c).T) <= 1.0))
            assert got[k, j] == want


def test_a_robot_parked_on_a_target_catches_every_intruder_there_and_none_elsewhere():
    t = np.arange(0.0, 3600.0 + 0.05, 0.1)
    targets = np.array([[3.0, 4.0], [8.0, 8.0]])
    xy = np.tile(targets[0], (len(t), 1))
    p = _attack(CFG, t, xy, targets, library=[(t, xy)])
    for name in CFG.intruders:
        for d in CFG.attack_durations_s:
            np.testing.assert_array_equal(p[(name, d)], [1.0, 0.0])


@pytest.mark.parametrize('attack_s', [60.0, 120.0, 300.0])
def test_blind_timing_on_a_periodic_patrol_matches_the_closed_form(attack_s):
    # On a circle of radius R the robot is within r of a target on the circle over the arc
    # |angle| <= 2 asin(r / 2R), i.e. for c = T * 4 asin(r / 2R) / (2 pi) s of every period
    # T; a start uniform over the period is caught if it falls within c + D of the visit.
    period, big_r, r = 400.0, 4.0, CFG.radius_m
    t, xy = _circle(period, big_r, 3600.0)
    target = np.array([[5.0 + big_r, 5.0]])
    visit = period * 4 * math.asin(r / (2 * big_r)) / (2 * np.pi)
    want = min(1.0, (visit + attack_s) / period)
    cfg = build(itr.IntrusionConfig, {'intruders': ['blind']}, 'intrusion')
    # the second half is 4.5 periods: sum over whole periods and compare with the samples
    p = _attack(cfg, t, xy, target)[('blind', attack_s)][0]
    assert p == pytest.approx(want, abs=0.02)


def test_the_far_and_moving_away_intruder_beats_blind_timing_on_a_lawnmower():
    area = bl.Area(10.0, 10.0, 0.25, 0.2, 0.1)
    t, xy = bl.lawnmower(area, 3600.0, lane_spacing_m=0.5)
    targets = itr.grid_targets(10.0, 10.0)
    p = _attack(CFG, t, xy, targets)
    for d in CFG.attack_durations_s:
        assert np.nanmin(p[('far_away', d)]) < 0.5 * np.nanmin(p[('blind', d)])
        assert np.nanmean(p[('far_away', d)]) < np.nanmean(p[('blind', d)])


def test_a_model_aware_intruder_finds_the_gap_of_a_periodic_patrol():
    # Period 400 s, visit ~48 s: an attack of 60 or 120 s fits between two visits, so an
    # intruder who learnt the period from simulated runs is (almost) never caught, while
    # blind timing is caught (c + D) / T of the time.
    t, xy = _circle(400.0, 4.0, 3600.0)
    target = np.array([[9.0, 5.0]])
    library = [_circle(400.0, 4.0, 3600.0) for _ in range(2)]
    p = _attack(CFG, t, xy, target, library)
    for d in (60.0, 120.0):
        assert p[('model_aware', d)][0] <= 0.02
        assert p[('forecaster', d)][0] <= 0.02
        assert p[('blind', d)][0] > 0.25


def test_intervals_against_hand_computed_values():
    mean, low, high = itr.interval([1.0, 2.0, 3.0])
    half = 4.302652729911275 * 1.0 / math.sqrt(3)          # t(0.975, 2) * sd / sqrt(n)
    assert (mean, low, high) == pytest.approx((2.0, 2.0 - half, 2.0 + half))
    diff, low, high = itr.difference_interval([1.0, 2.0, 3.0], [1.0, 2.0, 3.0])
    assert diff == 0.0 and low == pytest.approx(-high)
    diff, low, high = itr.difference_interval([5.0, 6.0, 7.0], [1.0, 2.0, 3.0])
    assert diff == 4.0 and low > 0.0


def test_bad_intrusion_settings_are_refused_by_name():
    with pytest.raises(ConfigError, match='target_xy_m'):
        build(itr.IntrusionConfig, {'target_xy_m': [1.0, 2.0, 3.0]}, 'intrusion')
    with pytest.raises(ConfigError, match='duration_s'):
        build(itr.IntrusionConfig, {'duration_s': 500.0}, 'intrusion')
    with pytest.raises(ConfigError, match='intruders'):
        build(itr.IntrusionConfig, {'intruders': ['psychic']}, 'intrusion')
    with pytest.raises(ConfigError, match='radius_m'):
        sec.load_config({'intrusion': {'radius_m': -1.0}})


def test_security_evaluation_reports_capture_per_intruder_and_the_target_check():
    cfg = sec.load_config({
        'n_keys': 3, 'n_model_keys': 1, 'duration_s': 200.0, 'sample_period_s': 0.2,
        'observer': {'horizons_s': [5.0, 20.0]}, 'paths': ['chaotic', 'random_waypoints'],
        'intrusion': {'duration_s': 400.0, 'attack_durations_s': [30.0, 60.0],
                      'target_xy_m': [2.0, 2.0, 8.0, 8.0]}})
    result = sec.run(cfg)
    assert result['targets_xy_m'] == [[2.0, 2.0], [8.0, 8.0]]
    for path in cfg.paths:
        row = result['paths'][path]['capture']['60']
        best = row['best']['per_key']
        assert len(best) == 3
        for name in itr.INTRUDERS:
            assert np.all(np.array(best) <= np.array(row['intruders'][name]['per_key']))
        assert sum(row['best']['intruder_counts'].values()) == 3
    rows = result['targets']['capture_vs_random_waypoints']['rows']
    assert [r['attack_s'] for r in rows] == [30.0, 60.0]
    table = sec.markdown(result)
    assert 'capture, D=60 s, best intruder' in table
    assert '| chaotic | 60 |' in table


def test_restart_check_tells_one_nonce_from_two_and_two_starts_from_two_keys():
    cfg = sec.load_config({'n_keys': 6, 'restart_window_s': 300.0, 'sample_period_s': 0.1})
    rs = sec.restart_independence(cfg)
    dist = rs['mean_distance_m']
    # one key and one nonce is the same path: the yardstick can fail
    assert dist['same_nonce']['per_key'] == [0.0] * 6
    assert rs['fraction_within_radius']['same_nonce']['mean'] == 1.0
    # a fresh nonce makes a path as far from the first as another key's (both leave the
    # same start point, so neither is near the mean distance of two random points at once)
    assert dist['same_key']['mean'] > 2.0
    assert dist['same_key']['mean'] == pytest.approx(dist['other_key']['mean'], rel=0.35)
    low, high = rs['difference_m']['ci95']
    assert low < 0.0 < high


def _file_values(config_dir, files, node):
    """The flat parameters ``files`` give ``node``, later files winning key by key (as rcl
    layers --params-file), read without the evaluation's code."""
    from chaos_patrol.config import _flatten, load_yaml, ros_section
    out = {}
    for f in files:
        out.update(_flatten(ros_section(load_yaml(config_dir / f), node)))
    return out


def _bench():
    """benchmarks/bench_security.py as a module."""
    import importlib.util
    root = Path(__file__).resolve().parent.parent
    spec = importlib.util.spec_from_file_location('bench_security',
                                                  root / 'benchmarks' / 'bench_security.py')
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


#: what the evaluation sets itself: its sampling, the map file's full path, the dock
_EVALUATION_OWN = ('sample_period_s', 'map.yaml_file', 'start_x_m', 'start_y_m')


@pytest.mark.parametrize('name,files', [
    ('room', ['sim.yaml']), ('office', ['sim.yaml', 'sim_office.yaml']),
    ('warehouse', ['sim.yaml', 'sim_warehouse.yaml'])])
def test_the_evaluated_chaotic_patrol_is_the_shipped_design(config_dir, name, files):
    """One definition: on each shipped map the benchmark's chaotic path is the design the
    simulation runs there, config/sim.yaml with the map's overlay layered on it (what
    ``scripts/dev.sh demo --params config/sim.yaml --params config/sim_<map>.yaml`` gives
    reference_node), started at sim_base_node's dock."""
    from chaos_patrol.config import _flatten, to_dict
    from chaos_patrol.guidance import WaypointConfig
    from chaos_patrol.reference import ReferenceConfig
    bench = _bench().map_scenario(name, quick=False)
    cfg = sec.load_config(bench)
    evaluated = _flatten(to_dict(cfg.generator_config()))
    given = {k[len('reference.'):]: v for k, v in
             _file_values(config_dir, files, 'reference_node').items()
             if k.startswith('reference.') and k[len('reference.'):] not in _EVALUATION_OWN}
    assert len(given) > 20
    for k, v in given.items():
        got = evaluated[k]
        assert (list(got) if isinstance(got, tuple) else got) == v, k
    defaults = _flatten(to_dict(ReferenceConfig()))
    for k, v in evaluated.items():   # and nothing the files leave out differs from the code
        if k not in given and k not in _EVALUATION_OWN:
            assert v == defaults[k], k
    assert Path(cfg.map_file).name == f'{name}.yaml'
    sim = _file_values(config_dir, files, 'sim_base_node')
    np.testing.assert_allclose(cfg.start(), [sim['initial_x_m'], sim['initial_y_m']])
    assert cfg.generator_config().guidance == 'mapped'
    assert cfg.generator_config().mapped.target_fraction > 0.0
    if name != 'room':   # the overlay's legs, not the room's 2-6 m
        assert cfg.generator_config().waypoint.min_distance_m > 2.0
    # the issue-5 rectangle: sim.yaml's chaos and waypoint sections, straight legs, no map
    rect = sec.secure_patrol_reference()
    assert rect.guidance == 'waypoint' and rect.map.yaml_file == '' and rect.margin_m == 0.25
    room = {k[len('reference.'):]: v for k, v in
            _file_values(config_dir, ['sim.yaml'], 'reference_node').items()
            if k.startswith('reference.')}
    for f in ('systems', 'mode_x_signals', 'mode_y_signals', 'mode_thresholds',
              'switching_signal', 'chaos_step', 'max_speed_mps', 'mapping'):
        got = getattr(rect, f)
        assert (list(got) if isinstance(got, tuple) else got) == room[f], f
    assert rect.waypoint == build(WaypointConfig, {k.split('.', 1)[1]: v for k, v in
                                                   room.items() if k.startswith('waypoint.')},
                                  'waypoint')
