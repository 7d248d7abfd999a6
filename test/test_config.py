"""The strict config loader and the shared velocity limiter."""

import math
from dataclasses import dataclass, field

import numpy as np
import pytest

from chaos_patrol.config import ConfigError, build, check, param, ros_section, to_dict
from chaos_patrol.control.base import Limits, limit_command


@dataclass(frozen=True)
class Inner:
    gain: float = param(1.0, 'a gain', low=0.0, high=10.0)
    names: tuple = param(['a'], 'names', choices=('a', 'b'))


@dataclass(frozen=True)
class Outer:
    rate_hz: int = param(50, 'rate', low=1, high=100)
    flag: bool = param(False, 'a flag')
    inner: Inner = field(default_factory=Inner)


def test_build_accepts_good_values_and_nests():
    c = build(Outer, {'rate_hz': 20, 'inner': {'gain': 2, 'names': ['b', 'a']}})
    assert c.rate_hz == 20 and c.inner.gain == 2.0 and c.inner.names == ('b', 'a')
    assert to_dict(c) == {'rate_hz': 20, 'flag': False,
                          'inner': {'gain': 2.0, 'names': ['b', 'a']}}


@pytest.mark.parametrize('mapping, message', [
    ({'rate': 5}, r"unknown key\(s\) \['rate'\]"),
    ({'rate_hz': 0}, r'rate_hz: 0 is outside the allowed range \[1, 100\]'),
    ({'rate_hz': 5.5}, 'rate_hz: expected an integer'),
    ({'flag': 'yes'}, 'flag: expected true or false'),
    ({'inner': {'gain': -1.0}}, r'inner.gain: -1.0 is outside the allowed range \[0.0, 10.0\]'),
    ({'inner': {'gain': float('nan')}}, 'inner.gain: expected a number, got NaN'),
    ({'inner': {'names': ['c']}}, r"inner.names: 'c' is not one of \['a', 'b'\]"),
    ({'inner': {'names': 'a'}}, 'inner.names: expected a list'),
    ({'inner': {'extra': 1}}, r"inner: unknown key\(s\) \['extra'\]"),
    ({'inner': 3}, 'inner: expected a mapping'),
])
def test_bad_values_are_rejected_with_the_key_and_the_range(mapping, message):
    with pytest.raises(ConfigError, match=message):
        build(Outer, mapping)


def test_check_returns_a_new_config_or_raises():
    c = Inner()
    assert check(c, 'gain', 3.0).gain == 3.0 and c.gain == 1.0
    with pytest.raises(ConfigError, match='gain'):
        check(c, 'gain', 11.0)
    with pytest.raises(ConfigError, match="unknown parameter 'nope'"):
        check(c, 'nope', 1)


def test_ros_section_merges_the_wildcard_block():
    data = {'/**': {'ros__parameters': {'a': 1, 'b': 2, 's': {'x': 1, 'y': 2}}},
            'node': {'ros__parameters': {'b': 3, 's': {'y': 4}}}}
    assert ros_section(data, 'node') == {'a': 1, 'b': 3, 's': {'x': 1, 'y': 4}}
    with pytest.raises(ConfigError, match='ros__parameters'):
        ros_section({'node': {'a': 1}}, 'node')


# Keys and node names on which ros_section must agree with rcl itself (a plain node name
# matches the root namespace only; /* is one token, /** any number including none).
_KEYS = ['/**', 'node', '/node', '/**/node', '/*/node', '/robot1/node', '/robot1/*',
         '/**/other', '/a/**/node', '/robot1/**']
_NAMES = [('node', '/'), ('node', '/robot1'), ('node', '/a/b'), ('other', '/robot1'),
          ('node', '/a')]


@pytest.mark.parametrize('name,namespace', _NAMES)
def test_ros_section_matches_node_keys_as_rcl_does(tmp_path, rclpy_context, name, namespace):
    import yaml
    from rclpy.node import Node

    data = {key: {'ros__parameters': {f'p{i}': i, 'last': i}} for i, key in enumerate(_KEYS)}
    path = tmp_path / 'params.yaml'
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    node = Node(name, namespace=namespace, context=rclpy_context,
                cli_args=['--ros-args', '--params-file', str(path)],
                automatically_declare_parameters_from_overrides=True)
    try:
        from_rcl = {p.name: p.value for p in node._parameters.values()
                    if p.name not in ('use_sim_time', 'start_type_description_service')}
    finally:
        node.destroy_node()
    assert ros_section(data, name, namespace) == from_rcl
    assert from_rcl  # every case matches at least the /** block


def test_limit_command_caps_magnitude_wheel_speed_and_rate():
    lim = Limits(v_max_mps=0.3, w_max_rps=2.0, a_max_mps2=1.0, alpha_max_rps2=10.0,
                 wheel_speed_max_mps=0.4, half_track_m=0.1)
    out = limit_command([5.0, 0.0], [0.3, 0.0], lim, 0.02)
    assert out[0] == pytest.approx(0.3)
    out = limit_command([0.3, 2.0], [0.3, 2.0], lim, 1.0)  # rim 0.3 + 0.2 > 0.4: scaled
    assert abs(out[0]) + abs(out[1]) * 0.1 == pytest.approx(0.4)
    assert out[1] / out[0] == pytest.approx(2.0 / 0.3)
    out = limit_command([0.3, 0.0], [0.0, 0.0], lim, 0.02)
    assert out[0] == pytest.approx(0.02)
    out = limit_command([math.nan, math.inf], [0.0, 0.0], lim, 0.02)
    assert np.all(out == 0.0)


class _Flaky:
    name = 'flaky'

    def __init__(self):
        self.resets = 0
        self.out = [0.2, 0.1]

    def reset(self):
        self.resets += 1

    def step(self, pose, ref, dt):
        if self.out is None:
            raise ValueError('singular')
        return np.array(self.out)


def test_safe_controller_never_sends_an_unsafe_command():
    from chaos_patrol.control.base import SafeController
    lim = Limits(a_max_mps2=1.0)
    flaky = _Flaky()
    safe = SafeController(flaky, lim)
    r = safe.step(np.zeros(3), None, 0.02)
    assert r.problem is None and r.command[0] == pytest.approx(0.02)  # rate limited
    flaky.out = [math.nan, 0.0]
    r = safe.step(np.zeros(3), None, 0.02)
    assert r.problem == 'controller output not finite' and np.all(r.command == 0.0)
    assert flaky.resets == 1
    safe.step(np.zeros(3), None, 0.02)
    assert flaky.resets == 1  # the same problem does not reset again
    flaky.out = None
    r = safe.step(np.zeros(3), None, 0.02)
    assert r.problem.startswith('controller error') and flaky.resets == 2
    r = safe.step(np.array([math.nan, 0.0, 0.0]), None, 0.02)
    assert r.problem == 'measurement not finite' and math.isnan(r.step_time_s)
    r = safe.step(np.zeros(3), None, 0.02, problem='odometry stale')
    assert r.problem == 'odometry stale' and np.all(r.command == 0.0)
