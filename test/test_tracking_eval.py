"""The tracking evaluation: geometric paths, conditions, variants, jump recoveries, governor."""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from chaos_patrol.config import ConfigError, build
from chaos_patrol.control.fpc import FuzzyPredictiveController
from chaos_patrol.evaluation import metrics
from chaos_patrol.evaluation.closed_loop import build_controller, run_closed_loop
from chaos_patrol.evaluation.paths import CurveConfig, curve_samples, outline
from chaos_patrol.evaluation.scenario import load_scenario, scenario_from_mapping

SCENARIOS = Path(__file__).resolve().parents[1] / 'config' / 'scenarios'
SQUARE = {'kind': 'polygon', 'centre_m': [3.0, 3.0], 'speed_mps': 0.2,
          'vertices_m': [-1, -1, 1, -1, 1, 1, -1, 1], 'area_width_m': 6.0,
          'area_height_m': 6.0}


@pytest.mark.parametrize('curve', [
    {'kind': 'circle', 'centre_m': [3.0, 3.0], 'size_m': [1.5, 1.5], 'area_width_m': 6.0,
     'area_height_m': 6.0},
    {'kind': 'lissajous', 'centre_m': [5.0, 5.0], 'size_m': [2.0, 1.0]},
    SQUARE])
def test_curves_run_at_constant_speed_inside_the_area_and_differ_per_seed(curve):
    cfg = build(CurveConfig, curve)
    paths = []
    for seed in range(4):
        s = curve_samples(cfg, seed, 30.0)
        xy = np.array([(p.x, p.y) for p in s])
        step = np.hypot(*np.diff(xy, axis=0).T)
        # a chord is never longer than the arc; only corners shorten it
        assert step.max() <= cfg.speed_mps * cfg.sample_period_s * (1 + 1e-6)
        assert np.median(step) == pytest.approx(cfg.speed_mps * cfg.sample_period_s, rel=1e-3)
        assert xy.min() >= cfg.margin_m - 1e-9
        assert xy[:, 0].max() <= cfg.area_width_m - cfg.margin_m + 1e-9
        assert xy[:, 1].max() <= cfg.area_height_m - cfg.margin_m + 1e-9
        paths.append(xy)
    assert min(np.abs(a - b).max() for i, a in enumerate(paths) for b in paths[i + 1:]) > 0.1


def test_a_curve_that_does_not_fit_is_refused_by_name():
    with pytest.raises(ConfigError, match='circle'):
        build(CurveConfig, {'kind': 'circle', 'centre_m': [1.0, 1.0], 'size_m': [2.0, 2.0]})
    with pytest.raises(ConfigError, match='vertices_m'):
        build(CurveConfig, {'kind': 'polygon', 'vertices_m': [0.0, 0.0, 1.0, 1.0]})
    plain = build(CurveConfig, dict(SQUARE, randomize=False))
    first = curve_samples(plain, 7, 1.0)[0]
    assert (first.x, first.y) == pytest.approx(tuple(outline(plain)[0] + 3.0))


def scenario(**extra):
    base = {'name': 't', 'duration_s': 4.0, 'settle_s': 1.0, 'seeds': 1,
            'references': [{'name': 'square', 'curve': SQUARE}],
            'controllers': ['kanayama'], 'robot': {'delay_s': 0.02}}
    base.update(extra)
    return scenario_from_mapping(base)


def test_conditions_override_the_scenario_sections_and_are_checked_by_name():
    sc = scenario(mismatch={'fraction': 0.1},
                  conditions=[{'name': 'nominal'},
                              {'name': 'weak', 'robot': {'fault_wheel': 'left'}},
                              {'name': 'noisy', 'noise': {'position_sigmas_m': [0.01, 0.02]}}])
    nominal, weak, noisy = sc.condition_list
    assert nominal.robot == sc.robot and nominal.mismatch.fraction == 0.1
    assert weak.robot.fault_wheel == 'left' and weak.robot.delay_s == 0.02
    assert noisy.noise.position_sigmas_m == (0.01, 0.02)
    assert sc.at(weak).robot.fault_wheel == 'left' and sc.at(weak).condition_name == 'weak'
    with pytest.raises(ConfigError, match=r'conditions\[0\].robot.fault_wheel'):
        scenario(conditions=[{'name': 'x', 'robot': {'fault_wheel': 'middle'}}])
    with pytest.raises(ConfigError, match='conditions'):
        scenario(conditions=[{'name': 'x'}, {'name': 'x'}])
    with pytest.raises(ConfigError, match='position_noise_m'):
        scenario(conditions=[{'name': 'x', 'robot': {'position_noise_m': 0.1}}])


def test_variants_build_the_changed_controller_under_their_own_name():
    sc = scenario(controllers=['t3fpc', 'frozen'],
                  variants={'frozen': {'controller': 't3fpc', 'fpc': {'adaptation_rate': 0.0}}})
    ctrl = build_controller(sc, 'frozen', 0, sc.references[0])
    assert ctrl.name == 'frozen' and ctrl.config.adaptation_rate == 0.0
    np.testing.assert_allclose(ctrl.position_center_m, [3.0, 3.0])     # the path's area
    with pytest.raises(ConfigError, match='variants.bad.fpc'):
        scenario(variants={'bad': {'controller': 't3fpc', 'fpc': {'adaptation_rate': -1}}})
    with pytest.raises(ConfigError, match='controllers'):
        scenario(controllers=['nobody'])


def test_the_recovery_after_a_jump_is_scored_apart():
    dt, v_max = 0.02, 0.3
    ref = np.zeros((800, 2))
    ref[:, 0] = 0.1 * dt * np.arange(800)
    ref[200:, 1] = 1.5                                  # a 1.5 m jump at step 200
    mask, jumps = metrics.recovery_mask(ref, dt, v_max, 1.0)
    assert jumps == 1
    n = math.ceil((math.hypot(1.5, 0.1 * dt) / v_max + 1.0) / dt)
    assert mask.sum() == n and mask[200] and mask[200 + n - 1] and not mask[200 + n]
    assert not mask[:200].any()
    # a jump sampled between two path samples spans two steps: one jump, its whole length
    split = ref.copy()
    split[200, 1] = 1.1
    mask2, jumps2 = metrics.recovery_mask(split, dt, v_max, 1.0)
    assert jumps2 == 1
    assert mask2.sum() == n + 1 and mask2[200] and mask2[201 + n - 1] and not mask2[201 + n]


def test_the_governor_keeps_a_weak_robot_on_a_path_it_cannot_follow_at_full_speed():
    curve = dict(SQUARE, kind='circle', size_m=[1.5, 1.5], speed_mps=0.3)
    common = dict(duration_s=12.0, settle_s=3.0, controllers=['kanayama'],
                  references=[{'name': 'circle', 'curve': curve}],
                  robot={'fault_wheel': 'right', 'fault_efficiency': 0.5})
    free = scenario(**common)
    governed = scenario(governor={'enabled': True}, **common)
    out = {}
    for name, sc in (('free', free), ('governed', governed)):
        run = run_closed_loop(sc, sc.references[0], 0, 0.0, 'kanayama')
        out[name] = metrics.run_metrics(run, sc.settle_s, 10.0)
    assert out['free']['progress'] == pytest.approx(1.0)
    assert out['governed']['progress'] < 0.95
    assert out['governed']['rmse_m'] < 0.6 * out['free']['rmse_m'], out


def test_the_shipped_tracking_scenarios():
    sc = load_scenario(SCENARIOS / 'tracking.yaml')
    assert sc.seeds >= 10 and sc.governor.enabled
    assert set(sc.controllers) == {'t3fpc', 't2fpc', 'npc', 'kanayama', 'pure_pursuit'}
    assert {c.name for c in sc.condition_list} >= {'nominal', 'mismatch', 'weak_wheel',
                                                   'delay', 'noise', 'all'}
    noise = {c.name: c for c in sc.condition_list}['noise']
    assert max(noise.noise.position_sigmas_m) == pytest.approx(0.02)
    kinds = {r.config.kind for r in sc.references if r.is_curve}
    assert {'circle', 'lissajous', 'polygon'} <= kinds
    assert [r.name for r in sc.references if r.stress] == ['example1_jumps']
    mapped = {r.name: r.config.map.yaml_file for r in sc.references
              if not r.is_curve and r.config.guidance == 'mapped'}
    assert mapped == {'room': 'room.yaml', 'office': 'office.yaml'}
    abl = load_scenario(SCENARIOS / 'tracking_ablations.yaml')
    assert {v.name for v in abl.variants} == {'t3fpc_no_adaptation', 't3fpc_no_bbo',
                                              't3fpc_no_predictive', 't3fpc_no_observer',
                                              't3fpc_no_delay_prediction',
                                              't3fpc_commanded_prediction'}
    cusps = load_scenario(SCENARIOS / 'tracking_cusps.yaml')
    assert cusps.duration_s >= 30.0 and cusps.seeds >= 20
    assert [(v.name, v.controller, v.overrides) for v in cusps.variants] == [
        ('t3fpc_reverse', 't3fpc', (('fpc', 'reverse', True),))]
    held = load_scenario(SCENARIOS / 'tracking_heldout.yaml')
    assert {r.config.kind for r in held.references if r.is_curve} == {'ellipse', 'lissajous',
                                                                      'polygon'}
    assert not {r.name for r in held.references} & {r.name for r in sc.references}
    assert held.first_seed >= sc.first_seed + sc.seeds   # other paths, other robots


def _heldout_cell(condition: str, reference: str, seed: int, **fpc_changes):
    """One t3fpc run of a held-out cell at the condition's (largest) noise, the fpc
    configuration changed by ``fpc_changes``: the run and its metrics."""
    held = load_scenario(SCENARIOS / 'tracking_heldout.yaml')
    sc = held.at({c.name: c for c in held.condition_list}[condition])
    ref = {r.name: r for r in sc.references}[reference]
    controller = build_controller(sc, 't3fpc', seed, ref)
    if fpc_changes:
        controller = FuzzyPredictiveController(
            dataclasses.replace(controller.config, **fpc_changes), controller.limits, 't3',
            area=ref.area_m)
    run = run_closed_loop(sc, ref, seed, max(sc.noise.position_sigmas_m), controller,
                          name='t3fpc')
    return run, metrics.run_metrics(run, sc.settle_s, sc.divergence_error_m)


def test_t3fpc_keeps_turning_when_a_weak_wheel_saturates_its_speed():
    # the held-out cell that showed it (3:2 lissajous, the left wheel at 50 % from 6 s,
    # seed 100): the robot needs a hard turn against the wheel while it lags at v_max.
    # Scaling the demand onto the box as a whole cut the turn with the speed, the robot
    # drifted outwards without bound (120.8 mm, growing to 200); clipping along and across
    # each on its own keeps the turn (71.2 mm, pure pursuit 87.3)
    run, out = _heldout_cell('weak_left', 'lissajous32_large', 100)
    assert out['rmse_m'] < 0.095 and out['max_error_m'] < 0.15, out


def test_t3fpc_takes_a_sharp_corner_forwards():
    # the held-out cell that showed it (triangle, 120 degree turns, 150 ms delay, seed 101):
    # at the corner the lead of P swings round against the heading; with v < 0 allowed the
    # robot reversed (v -0.19 m/s), lost the corner and lagged (51.2 mm, peak 149, the
    # governor slowed the path to progress 0.89); forwards only it takes it (18.4 mm)
    run, out = _heldout_cell('delay150', 'triangle', 101)
    assert out['rmse_m'] < 0.03 and out['progress'] > 0.95, out
    assert np.nanmin(run.command[:, 0]) > -1e-12         # never backwards (to rounding)


def test_t3fpc_filters_measurement_noise_and_keeps_its_gains_for_model_error():
    # the held-out cells that showed it (slow figure eight, seed 100): with sigma = 30 mm
    # the fixed gains let the estimate follow the noise (6.58 mm, Kanayama 6.01); the
    # noise-adaptive bandwidth filters it (4.38). With every condition at once (the same
    # noise, +-30 %, a 50 % wheel, 150 ms) the innovation is coloured and the gains stay
    # up (18.88 against 18.43; gains lowered for the noise alone lose: 35 mm)
    # (both without the cross-track correction, whose gain the noise estimate scales)
    _, noisy = _heldout_cell('noise30', 'slow_figure8', 100, cross_track_gain=0.0)
    _, noisy_fixed = _heldout_cell('noise30', 'slow_figure8', 100, noise_adaptive=False,
                                   cross_track_gain=0.0)
    assert noisy['rmse_m'] < 0.8 * noisy_fixed['rmse_m'], (noisy, noisy_fixed)
    _, every = _heldout_cell('all', 'slow_figure8', 100, cross_track_gain=0.0)
    _, every_fixed = _heldout_cell('all', 'slow_figure8', 100, noise_adaptive=False,
                                   cross_track_gain=0.0)
    assert every['rmse_m'] < 1.05 * every_fixed['rmse_m'], (every, every_fixed)


def test_t3fpc_brings_the_axle_back_after_a_corner():
    # the held-out cell that showed it (pentagon, every parameter up to 30 % higher, seed
    # 100): after each corner P is back on its reference while the axle returns only at
    # v / d_p (7.06 mm, pure pursuit 8.9 on 3 seeds); P's reference moved against the
    # axle's cross-track error brings it back twice as fast (3.29)
    _, out = _heldout_cell('mismatch_high', 'pentagon', 100)
    _, off = _heldout_cell('mismatch_high', 'pentagon', 100, cross_track_gain=0.0)
    assert out['rmse_m'] < 0.6 * off['rmse_m'], (out, off)


@pytest.mark.parametrize('stack', [['sim.yaml'], ['robot.yaml'], ['sim.yaml', 'example1.yaml'],
                                   ['sim.yaml', 'example2.yaml']])
def test_the_shipped_controller_scales_its_inputs_to_the_reference_area(stack):
    from chaos_patrol.config import load_yaml, ros_section

    ref, ctl = {}, {}
    for name in stack:
        data = load_yaml(SCENARIOS.parent / name)
        ref.update(ros_section(data, 'reference_node').get('reference', {}))
        ctl.update(ros_section(data, 'controller_node').get('control', {}))
    area = [0.0, 0.0, ref.get('area_width_m', 10.0), ref.get('area_height_m', 10.0)]
    assert ctl.get('patrol_area_m', [0.0, 0.0, 10.0, 10.0]) == area


def test_the_readme_table_marks_the_best_and_names_the_best_peer():
    def row(ref, cond, sigma, name, mm, ci=1.0):
        return {'reference': ref, 'condition': cond, 'sigma_m': sigma, 'controller': name,
                'rmse_mean_m': mm * 1e-3, 'rmse_ci95_m': ci * 1e-3}
    rows = [row('circle', 'nominal', 0.0, 't3fpc', 2.0), row('circle', 'nominal', 0.0, 'pp', 3.0),
            row('circle', 'noise', 0.01, 't3fpc', 5.2), row('circle', 'noise', 0.01, 'pp', 5.0),
            row('circle', 'noise', 0.02, 't3fpc', 9.0), row('circle', 'noise', 0.02, 'pp', 6.0),
            row('circle', 'noise', 0.02, 'ablation', 1.0)]
    table = metrics.controller_table(rows, 't3fpc', ['t3fpc', 'pp'], ['circle'],
                                     ['nominal', 'noise']).splitlines()
    assert table[0] == '| path | nominal σ=0 | noise σ=10 | noise σ=20 |'
    assert table[2] == ('| circle | **2.0 ± 1.0** | 5.2 ± 1.0 (pp 5.0)* | '
                        '9.0 ± 1.0 (pp 6.0) |')     # the ablation is no peer
