"""Headless evaluation: scenario loader, metrics, paired closed loop, CLI (issue 3, 3 and 5)."""

import dataclasses
import io
import json
import math
from pathlib import Path

import numpy as np
import pytest

from chaos_patrol.config import ConfigError
from chaos_patrol.control.registry import CONTROLLER_NAMES
from chaos_patrol.evaluation import cli, closed_loop, metrics
from chaos_patrol.evaluation.closed_loop import (RecordedReference, RunRecord, record_reference,
                                                 run_closed_loop, run_paired)
from chaos_patrol.evaluation.scenario import (EXAMPLES, MismatchConfig, NoiseConfig, Scenario,
                                              load_scenario, reference_key,
                                              scenario_from_mapping, true_robot)
from chaos_patrol.reference import ReferenceBuffer, SecureReference
from chaos_patrol.robot import RobotParams

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / 'config' / 'scenarios'


def scenario(**overrides):
    """A short scenario on both examples; ``overrides`` are top-level scenario keys."""
    data = {'references': ['example1', 'example2'], 'duration_s': 8.0, 'settle_s': 2.0,
            'controllers': ['kanayama', 'pure_pursuit']}
    data.update(overrides)
    return scenario_from_mapping(data)


# ---------------------------------------------------------------------- scenario loader
@pytest.mark.parametrize('mapping, named', [
    ({'durration_s': 5.0}, 'durration_s'),
    ({'robot': {'wheel_radius': 0.03}}, 'wheel_radius'),
    ({'noise': {'sigma': [0.01]}}, 'sigma'),
    ({'control': {'limits': {'vmax': 1.0}}}, 'vmax'),
    ({'duration_s': -1.0}, 'duration_s'),
    ({'rate_hz': 'fast'}, 'rate_hz'),
    ({'seeds': 2.5}, 'seeds'),
    ({'settle_s': 100.0}, 'settle_s'),
    ({'controllers': ['kanayama', 'lqr']}, 'controllers'),
    ({'controllers': []}, 'controllers'),
    ({'mismatch': {'fraction': 1.5}}, 'mismatch.fraction'),
    ({'mismatch': {'parameters': ['colour']}}, 'mismatch.parameters'),
    ({'noise': {'position_sigmas_m': [0.01, -0.02]}}, 'position_sigmas_m'),
    ({'noise': {'position_sigmas_m': [0.01, 0.01]}}, 'position_sigmas_m'),
    ({'robot': {'position_noise_m': 0.01}}, 'robot.position_noise_m'),
    ({'robot': {'fault_wheel': 'middle'}}, 'robot.fault_wheel'),
    ({'plot_sigma_m': 0.3}, 'plot_sigma_m'),
    ({'references': ['example9']}, 'references[0]'),
    ({'references': []}, 'references'),
    ({'references': [{'name': 'r', 'colour': 1}]}, 'colour'),
    ({'references': [{'base': 'example1'}]}, 'references[0].name'),
    ({'references': [{'name': 'r', 'base': 'example7'}]}, 'references[0].base'),
    ({'references': [{'name': 'r', 'config': {'margin': 1.0}}]}, 'margin'),
    ({'references': [{'name': 'r', 'base': 'example1', 'config': {'max_speed_mps': -1.0}}]},
     'references[0].config.max_speed_mps'),
    ({'references': ['example1', {'name': 'example1', 'base': 'example2'}]}, 'references'),
])
def test_loader_rejects_unknown_keys_and_bad_values_by_name(mapping, named):
    with pytest.raises(ConfigError, match=named.replace('[', r'\[').replace(']', r'\]')):
        scenario_from_mapping(mapping)


def test_loader_builds_nested_sections_and_reference_overrides():
    sc = scenario_from_mapping({
        'references': ['example2', {'name': 'wide', 'base': 'example1',
                                    'config': {'area_width_m': 8.0}}],
        'robot': {'delay_s': 0.05}, 'noise': {'position_sigmas_m': [0.0, 0.05]},
        'control': {'limits': {'v_max_mps': 0.25}}, 'seeds': 3, 'first_seed': 7})
    assert [r.name for r in sc.references] == ['example2', 'wide']
    assert sc.references[0].config.mode_thresholds == (-10.0, 0.0, 10.0)
    assert sc.references[1].config.area_width_m == 8.0
    assert sc.references[1].config.mode_x_signals == tuple(EXAMPLES['example1']['mode_x_signals'])
    assert sc.robot.delay_s == 0.05 and sc.control.limits.v_max_mps == 0.25
    assert sc.seed_list == [7, 8, 9] and sc.plot_sigma == 0.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        sc.seeds = 4
    short = sc.replace(duration_s=4.0, settle_s=1.0)     # applied together
    assert (short.duration_s, short.settle_s, short.n_steps) == (4.0, 1.0, 200)
    with pytest.raises(ConfigError, match='settle_s'):
        sc.replace(duration_s=4.0)
    with pytest.raises(ConfigError, match='seeds'):
        sc.replace(seeds=0)


def test_shipped_scenarios_load(tmp_path):
    smoke = load_scenario(SCENARIOS / 'smoke.yaml')
    ex3 = load_scenario(SCENARIOS / 'example3.yaml')
    assert ex3.seeds >= 20
    assert sorted(ex3.noise.position_sigmas_m) == [0.0, 0.01, 0.02, 0.05]
    assert set(ex3.controllers) == set(CONTROLLER_NAMES)
    assert [r.name for r in ex3.references] == ['example1', 'example2']
    assert ex3.mismatch.fraction == 0.3 and ex3.robot.fault_wheel != 'none'
    assert ex3.robot.delay_s > 0.0
    assert smoke.duration_s <= 10.0
    bad = tmp_path / 'bad.yaml'
    bad.write_text('name: bad\nseeds: 0\n')
    with pytest.raises(ConfigError, match=r'bad\.yaml: seeds'):
        load_scenario(bad)


def test_docs_list_every_scenario_key():
    text = (ROOT / 'docs' / 'evaluation.md').read_text()
    for cls, prefix in ((Scenario, ''), (MismatchConfig, 'mismatch.'), (NoiseConfig, 'noise.'),
                        (RobotParams, 'robot.')):
        for f in dataclasses.fields(cls):
            assert f'`{prefix}{f.name}`' in text, f'{prefix}{f.name} missing from the docs'


def test_mismatch_is_drawn_per_seed_within_the_fraction():
    sc = scenario(mismatch={'fraction': 0.3})
    nominal = sc.robot
    a, b, a2 = true_robot(sc, 0), true_robot(sc, 1), true_robot(sc, 0)
    assert a == a2 and a != b
    for name in sc.mismatch.parameters:
        ratio = getattr(a, name) / getattr(nominal, name)
        assert 0.7 - 1e-12 <= ratio <= 1.3 + 1e-12, name
    assert a.steps_per_rev == nominal.steps_per_rev
    assert a.position_noise_m == 0.0 and a.heading_noise_rad == 0.0


@pytest.mark.parametrize('bias, low, high', [(-0.15, 0.7, 1.0), (0.15, 1.0, 1.3)])
def test_a_biased_mismatch_is_one_sided_and_keeps_the_symmetric_draws(bias, low, high):
    # the held-out "-30 % only" and "+30 % only": the same unit draws, shifted by the bias
    sc = scenario(mismatch={'fraction': 0.15, 'bias': bias})
    sym = scenario(mismatch={'fraction': 0.15})
    for seed in range(5):
        a, s = true_robot(sc, seed), true_robot(sym, seed)
        for name in sc.mismatch.parameters:
            ratio = getattr(a, name) / getattr(sc.robot, name)
            assert low - 1e-12 <= ratio <= high + 1e-12, name
            assert ratio - getattr(s, name) / getattr(sc.robot, name) == pytest.approx(bias)
    only_bias = true_robot(scenario(mismatch={'bias': -0.3}), 0)
    assert only_bias.mass_kg == pytest.approx(0.7 * sc.robot.mass_kg)
    with pytest.raises(ConfigError, match='mismatch.bias'):
        scenario(mismatch={'fraction': 0.5, 'bias': 0.5})


# ---------------------------------------------------------------------- metrics
def test_metrics_on_hand_made_signals():
    assert metrics.rmse(np.full(10, 0.3)) == pytest.approx(0.3)
    assert metrics.rmse(np.array([3.0, 4.0])) == pytest.approx(math.sqrt(12.5))
    pose = np.zeros((4, 3))
    ref = np.array([[0.3, 0.4]] * 4)
    assert metrics.tracking_error(pose, ref) == pytest.approx(np.full(4, 0.5))
    per_mode = metrics.per_mode_rmse(np.array([1.0, 1.0, 2.0, 2.0]), np.array([0, 0, 3, 3]))
    assert per_mode == {'0': pytest.approx(1.0), '3': pytest.approx(2.0)}
    square = np.column_stack([np.tile([0.1, -0.1], 50), np.full(100, 0.5)])
    assert metrics.chatter(square) == pytest.approx([0.2, 0.0])
    assert metrics.effort(square) == pytest.approx([0.1, 0.5])
    point = metrics.estimated_point(np.array([[1.0, 2.0, np.pi / 2]]), 0.1)
    assert point[0] == pytest.approx([1.0, 2.1, np.pi / 2])
    med, p99 = metrics.quantiles_ms(np.array([0.001] * 99 + [0.010, np.nan]))
    assert med == pytest.approx(1.0) and 1.0 <= p99 <= 10.0


def _record(offset, n=200, dt=0.1, estimate=None, name='c', seed=0):
    t = dt * np.arange(n)
    ref = np.column_stack([0.1 * t, np.ones(n)])
    pose = np.column_stack([ref[:, 0], ref[:, 1] + offset, np.zeros(n)])
    cmd = np.column_stack([np.full(n, 0.1), np.zeros(n)])
    est = np.full((n, 2), np.nan) if estimate is None else pose[:, :2] + estimate
    return RunRecord(name, 'r', seed, 0.0, dt, t, ref, (t >= 10.0).astype(int), pose,
                     pose.copy(), cmd.copy(), cmd, np.full(n, 0.001), est,
                     np.zeros(n, dtype=bool), wall_time_s=1.0)


def test_run_metrics_constant_offset_and_divergence():
    m = metrics.run_metrics(_record(0.05, estimate=np.array([0.0, 0.02])), 5.0, 1.0)
    assert m['rmse_m'] == pytest.approx(0.05) and m['max_error_m'] == pytest.approx(0.05)
    assert m['rmse_per_mode_m'] == {'0': pytest.approx(0.05), '1': pytest.approx(0.05)}
    assert m['estimator_rmse_m'] == pytest.approx(0.02)
    assert m['chatter_v_mps'] == 0.0 and m['effort_v_mps'] == pytest.approx(0.1)
    assert m['step_ms_median'] == pytest.approx(1.0) and not m['diverged']
    assert m['realtime_factor'] == pytest.approx(20.0)
    assert math.isnan(metrics.run_metrics(_record(0.05), 5.0, 1.0)['estimator_rmse_m'])
    trailing = _record(0.0)              # heading +x, axle 0.1 m behind the reference point
    trailing.pose[:, 0] -= 0.1
    trailing.point_offset_m = 0.1        # the steered point does not change what is scored
    assert metrics.run_metrics(trailing, 5.0, 1.0)['rmse_m'] == pytest.approx(0.1)
    assert metrics.run_metrics(_record(1.5), 5.0, 1.0)['diverged']
    broken = _record(0.05)
    broken.pose[150:] = np.nan
    assert metrics.run_metrics(broken, 5.0, 1.0)['diverged']


def test_aggregate_counts_paired_wins_and_the_table_marks_the_best():
    runs = [metrics.run_metrics(_record(off, name=name, seed=seed), 5.0, 1.0)
            for seed, offsets in enumerate([(0.01, 0.02), (0.03, 0.02), (0.01, 0.05)])
            for name, off in zip(('a', 'b'), offsets)]
    rows = {(r['reference'], r['controller']): r for r in metrics.aggregate(runs)}
    assert rows[('r', 'a')]['wins'] == 2 and rows[('r', 'b')]['wins'] == 1
    assert rows[('r', 'a')]['rmse_mean_m'] == pytest.approx((0.01 + 0.03 + 0.01) / 3)
    assert rows[('all', 'a')]['n'] == 3
    table = metrics.noise_table(metrics.aggregate(runs), 'r', ['a', 'b'])
    assert '| a | **16.7' in table and '| b | 30.0' in table and '2/3' in table


# ---------------------------------------------------------------------- closed loop
def test_recorded_reference_replays_the_generator_exactly():
    sc = scenario()
    ref = sc.references[1]
    rec = record_reference(sc, ref, 3)
    live = ReferenceBuffer(SecureReference(ref.config, reference_key(3)))
    replay = ReferenceBuffer(rec.fresh())
    times = np.arange(0.0, sc.duration_s, 0.02 * 7)
    modes = closed_loop.modes_at(rec, times)
    for t, mode in zip(times, modes):
        assert np.array_equal(live.window(t, 0.6, 0.02)[1], replay.window(t, 0.6, 0.02)[1])
        assert live.mode_at(t) == replay.mode_at(t)
        assert live.mode_at(t)[0] == mode
    with pytest.raises(RuntimeError, match='recorded reference ends'):
        RecordedReference(ref.config, rec._samples[:3]).advance(10.0)


def test_paired_runs_share_the_noise_draws_the_robot_and_the_path():
    sc = scenario(noise={'position_sigmas_m': [0.01, 0.03], 'heading_sigma_rad': 0.01},
                  mismatch={'fraction': 0.3}, duration_s=4.0, settle_s=1.0)
    runs = run_paired(sc, sc.references[0], seed=5)
    assert [(r.sigma_m, r.controller) for r in runs] == [
        (0.01, 'kanayama'), (0.01, 'pure_pursuit'), (0.03, 'kanayama'), (0.03, 'pure_pursuit')]
    noise = [r.measured - r.pose for r in runs]
    for n in noise:
        n[:, 2] = np.remainder(n[:, 2] + np.pi, 2 * np.pi) - np.pi
    # equal up to the rounding of (pose + noise) - pose; different draws differ by ~1e-2
    assert np.allclose(noise[0], noise[1], rtol=0, atol=1e-12)
    assert np.allclose(noise[2], noise[3], rtol=0, atol=1e-12)
    assert np.allclose(noise[2][:, :2], 3.0 * noise[0][:, :2], atol=1e-12)
    assert np.allclose(noise[2][:, 2], noise[0][:, 2], atol=1e-12)
    assert np.std(noise[0][:, :2]) == pytest.approx(0.01, rel=0.15)
    for r in runs[1:]:
        assert np.array_equal(r.ref, runs[0].ref) and np.array_equal(r.mode, runs[0].mode)
    assert not np.array_equal(runs[0].pose, runs[1].pose)   # the controllers do differ
    other = run_paired(sc, sc.references[0], seed=6, controllers=['kanayama'], sigmas=[0.01])
    assert not np.allclose(other[0].measured - other[0].pose, noise[0], rtol=0, atol=1e-3)


#: "Follows the path", on the nominal robot under sigma = 20 mm position noise, after a 2 s
#: settle, while the reference travels well over a metre: the robot (its axle, what every
#: metric of the evaluation scores; the offset-point controllers lead their point P by d_p
#: along the path so that the axle is on it) has RMSE <= 0.15 m and max error <= 0.35 m: it
#: stays within its own footprint (wheel separation 0.18 m). The lag of a 0.25 m/s path
#: behind 0.05 s of transport delay and motor lag is 0.0125 m and the noise passed through a
#: tracking bandwidth of a few rad/s adds millimetres, so 0.15 m leaves room for the start and
#: the mode switches; a robot that stays put is more than six times beyond it.
FOLLOW_RMSE_M = 0.15
FOLLOW_MAX_M = 0.35
FOLLOW_CONTROLLERS = [c for c in ('kanayama', 'pure_pursuit', 't3fpc', 't2fpc', 'npc')
                      if c in CONTROLLER_NAMES]


@pytest.fixture(scope='module')
def follow_scenario():
    return scenario(duration_s=20.0, settle_s=2.0, noise={'position_sigmas_m': [0.02]},
                    controllers=FOLLOW_CONTROLLERS)


@pytest.mark.parametrize('example', ['example1', 'example2'])
@pytest.mark.parametrize('name', FOLLOW_CONTROLLERS)
def test_closed_loop_follows_the_examples_under_noise(follow_scenario, example, name):
    ref = next(r for r in follow_scenario.references if r.name == example)
    run = run_closed_loop(follow_scenario, ref, 1, 0.02, name)
    m = metrics.run_metrics(run, follow_scenario.settle_s, follow_scenario.divergence_error_m)
    travelled = np.sum(np.hypot(*np.diff(run.ref, axis=0).T))
    assert travelled > 1.5
    assert m['rmse_m'] <= FOLLOW_RMSE_M, m
    assert m['max_error_m'] <= FOLLOW_MAX_M, m
    assert not m['diverged'] and m['stopped_steps'] == 0


class Idle:
    """A controller that never moves: the follow bound must reject it."""

    name = 'idle'

    def reset(self):
        pass

    def step(self, pose, ref, dt):
        return np.zeros(2)


def test_follow_bound_rejects_a_robot_that_does_not_follow(follow_scenario):
    for ref in follow_scenario.references:
        run = run_closed_loop(follow_scenario, ref, 1, 0.02, Idle())
        m = metrics.run_metrics(run, follow_scenario.settle_s, 1.0)
        assert m['rmse_m'] > 6 * FOLLOW_RMSE_M


class Faulty:
    """Returns NaN, inf, raises, or a sane command, in turn; counts resets."""

    name = 'faulty'

    def __init__(self):
        self.k = 0
        self.resets = 0
        self.estimate = np.array([np.nan, np.nan])

    def reset(self):
        self.resets += 1

    def step(self, pose, ref, dt):
        assert np.all(np.isfinite(pose)), 'a non-finite pose reached the controller'
        self.k += 1
        kind = self.k % 4
        if kind == 0:
            return np.array([np.nan, 0.1])
        if kind == 1:
            return np.array([0.1, np.inf])
        if kind == 2:
            raise FloatingPointError('overflow')
        return np.array([0.2, 0.5])


def test_nonfinite_measurements_and_outputs_never_reach_the_plant(monkeypatch):
    sent = []
    original = closed_loop.DiffDriveSim.set_wheel_rates

    def spy(self, rate_r, rate_l):
        sent.append((rate_r, rate_l))
        original(self, rate_r, rate_l)

    monkeypatch.setattr(closed_loop.DiffDriveSim, 'set_wheel_rates', spy)
    sc = scenario(noise={'position_sigmas_m': [0.02], 'nonfinite_rate': 0.3}, duration_s=4.0,
                  settle_s=1.0)
    ref = sc.references[0]
    ctl = Faulty()
    run = run_closed_loop(sc, ref, 2, 0.02, ctl)
    bad_meas = ~np.isfinite(run.measured).all(axis=1)
    assert 0.15 < bad_meas.mean() < 0.45
    assert len(sent) == sc.n_steps and np.isfinite(sent).all()
    assert np.isfinite(run.command).all()
    bad_out = ~np.isfinite(run.raw_command).all(axis=1)
    assert run.stopped[bad_meas | bad_out].all()
    assert np.all(run.command[run.stopped] == 0.0)
    assert np.isnan(run.step_time_s[bad_meas]).all()
    assert ctl.resets >= 2
    # a real controller under the same faults: finite commands, tracking resumes
    run = run_closed_loop(sc, ref, 2, 0.02, 'kanayama')
    assert np.isfinite(run.command).all() and np.any(run.command[:, 0] > 0.05)


# ---------------------------------------------------------------------- CLI
def _strict_json(text):
    def reject(value):
        raise ValueError(f'non-standard JSON constant {value}')
    return json.loads(text, parse_constant=reject)


def test_cli_runs_the_smoke_scenario_end_to_end(tmp_path, capsys):
    out = tmp_path / 'smoke'
    assert cli.main([str(SCENARIOS / 'smoke.yaml'), '--out', str(out), '--jobs', '2']) == 0
    doc = _strict_json((out / 'metrics.json').read_text())
    sc = load_scenario(SCENARIOS / 'smoke.yaml')
    n = len(sc.references) * sc.seeds * len(sc.controllers) * len(sc.noise.position_sigmas_m)
    assert len(doc['runs']) == n
    lines = (out / 'runs.jsonl').read_text().splitlines()
    assert sorted(json.dumps(_strict_json(x), sort_keys=True) for x in lines) == sorted(
        json.dumps(r, sort_keys=True) for r in doc['runs'])
    assert {r['controller'] for r in doc['runs']} == set(sc.controllers)
    for r in doc['runs']:
        assert 0.0 < r['rmse_m'] < 1.0 and not r['diverged']
    assert set(doc['speed']) == set(sc.controllers)
    assert doc['scenario']['references'][0]['name'] == 'example1'
    pngs = sorted(p.name for p in out.glob('*.png'))
    assert (out / 'metrics.json').exists() and (out / 'noise_table.md').exists()
    assert pngs == sorted(['noise_table.png', 'error_base.png']
                          + [f'{kind}_{r.name}.png' for r in sc.references
                             for kind in ('trajectories', 'controls', 'estimation')])
    for name in pngs:
        assert (out / name).read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    table = (out / 'noise_table.md').read_text()
    assert '## all' in table and '| kanayama |' in table
    err = capsys.readouterr().err
    assert '100.0%' in err and f'{n}/{n} runs' in err


def test_cli_reports_bad_scenarios_by_name(tmp_path, capsys):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('name: bad\nnoise:\n  position_sigma: [0.1]\n')
    assert cli.main([str(bad), '--out', str(tmp_path / 'o')]) == 2
    assert 'position_sigma' in capsys.readouterr().err
    assert cli.main([str(SCENARIOS / 'smoke.yaml'), '--seeds', '0', '--quiet']) == 2
    assert not (tmp_path / 'o').exists()


def test_progress_bar_plain_text():
    stream = io.StringIO()
    bar = cli.ProgressBar(20, stream)
    for _ in range(20):
        bar.update()
    lines = stream.getvalue().splitlines()
    assert 2 <= len(lines) <= 11
    assert lines[-1].startswith('[' + '#' * 30 + ']') and '20/20 runs' in lines[-1]
