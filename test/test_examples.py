"""The paper's examples: one definition, complete files, the same in the evaluation and tests.

Found 4 of issue 11: ``config/example1.yaml`` over ``sim.yaml`` was not the paper's Example 1
(it kept waypoint guidance, the key-permuted table and the shifted thresholds, so
``switching: jump`` was ignored), "Example 1" was defined three times differently, the
README's command drove the robot into sim.yaml's obstacle, and robot.yaml was not the tuned
secure design.
"""

import pytest

from chaos_patrol import config as cfg
from chaos_patrol import examples
from chaos_patrol.reference import ReferenceConfig
from chaos_patrol.nodes.reference_node import ReferenceNodeConfig
from chaos_patrol.nodes.sim_base_node import SimBaseConfig

# what the secure design adds to the paper (docs/security.md), common to sim.yaml and robot.yaml
DESIGN_KEYS = ('systems', 'switching_signal', 'mode_thresholds', 'mode_x_signals',
               'mode_y_signals', 'switching_period_s', 'mapping', 'randomize_table',
               'randomize_thresholds', 'chaos_step')


@pytest.mark.parametrize('name', sorted(examples.PAPER))
def test_shipped_example_files_are_generated_from_the_one_definition(config_dir, name):
    assert (config_dir / f'{name}.yaml').read_text() == examples.parameter_file(name), \
        'regenerate: python -m chaos_patrol.examples config'


@pytest.mark.parametrize('name', sorted(examples.PAPER))
def test_an_example_over_sim_yaml_is_the_paper_example(config_dir, name):
    layered = {}
    for f in ('sim.yaml', f'{name}.yaml'):
        section = cfg.ros_section(cfg.load_yaml(config_dir / f), 'reference_node', '/robot1')
        layered.update(cfg._flatten(cfg.declared_only(ReferenceNodeConfig, section)))
    ref = cfg.build(ReferenceNodeConfig, cfg.nest(layered)).reference
    want = cfg.build(ReferenceConfig, examples.reference_section(name))
    assert ref == want
    assert ref.guidance == 'track' and ref.track.switching == 'jump'
    assert not ref.randomize_table and not ref.randomize_thresholds
    # the world: the example's walls, and no obstacle inside them
    world = {}
    for f in ('sim.yaml', f'{name}.yaml'):
        section = cfg.ros_section(cfg.load_yaml(config_dir / f), 'sim_base_node', '/robot1')
        world.update(cfg._flatten(cfg.declared_only(SimBaseConfig, section)))
    sim = cfg.build(SimBaseConfig, cfg.nest(world))
    walls = (sim.ranging.area_width_m, sim.ranging.area_height_m)
    assert walls == (ref.area_width_m, ref.area_height_m)
    for cx, cy, r in sim.ranging.circles():
        assert cx - r >= ref.area_width_m or cy - r >= ref.area_height_m or \
            cx + r <= 0.0 or cy + r <= 0.0, (cx, cy, r)
    for x0, y0, x1, y1 in sim.ranging.boxes():
        assert x0 >= ref.area_width_m or y0 >= ref.area_height_m or x1 <= 0 or y1 <= 0


def test_the_evaluation_and_the_tests_use_the_same_examples():
    import test_reference
    from chaos_patrol.evaluation import scenario
    for name, paper, tests in (('example1', scenario.EXAMPLE_1, test_reference.EXAMPLE1),
                               ('example2', scenario.EXAMPLE_2, test_reference.EXAMPLE2)):
        assert paper == examples.reference_section(name, track={'switching': 'bumpless'})
        for key, value in tests.items():
            assert examples.PAPER[name][key] == value, (name, key)


def test_robot_yaml_carries_the_tuned_secure_design(config_dir):
    def reference(f):
        return cfg.ros_section(cfg.load_yaml(config_dir / f), 'reference_node',
                               '/robot1')['reference']
    sim, robot = reference('sim.yaml'), reference('robot.yaml')
    for key in DESIGN_KEYS:
        assert robot.get(key) == sim.get(key), key
    # sim.yaml patrols a shipped map; robot.yaml the measured rectangle until the user has a map
    assert sim['guidance'] == 'mapped' and robot['guidance'] == 'waypoint'
    assert robot['waypoint']['chaos_time_per_switch'] == \
        sim['waypoint']['chaos_time_per_switch']
