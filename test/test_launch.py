"""The launch files, run against a recording stand-in for launch / launch_ros.

Found 8 of issue 11: the launch files were only compiled. The PyPI wheels have no launch_ros,
so ``generate_launch_description()`` runs here with stand-ins for ``launch``,
``launch.actions``, ``launch.substitutions``, ``launch_ros.actions`` and
``ament_index_python.packages`` that record every action. Every ``Node(...)`` is checked
against the colcon install space: the executable exists (or is robot_state_publisher, from
apt), its parameter files exist and give the node its parameters under the namespace, its
parameter dicts name declared parameters, and the URDF has the frames the nodes publish.
"""

from __future__ import annotations

import contextlib
import importlib.util
import sys
import types
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from chaos_patrol import config as cfg

ROOT = Path(__file__).resolve().parent.parent
NEEDS_ROS = True    # the colcon install space


class LaunchConfiguration:
    def __init__(self, name, default=None):
        self.name = name


class DeclareLaunchArgument:
    def __init__(self, name, default_value=None, description=''):
        self.name, self.default_value, self.description = name, default_value, description


class LaunchDescription:
    def __init__(self, actions):
        self.actions = list(actions)


class Node:
    KNOWN = {'package', 'executable', 'name', 'namespace', 'parameters', 'remappings',
             'arguments', 'output', 'ros_arguments', 'respawn', 'respawn_delay'}

    def __init__(self, **kwargs):
        unknown = set(kwargs) - self.KNOWN
        assert not unknown, f'Node() got unknown arguments {sorted(unknown)}'
        assert 'package' in kwargs and 'executable' in kwargs, kwargs
        self.kwargs = kwargs


class OpaqueFunction:
    def __init__(self, function):
        self.function = function


@contextlib.contextmanager
def stand_ins(share: Path):
    """``launch``, ``launch_ros`` and ``ament_index_python`` replaced by the recorders."""
    fakes = {
        'launch': types.SimpleNamespace(LaunchDescription=LaunchDescription),
        'launch.actions': types.SimpleNamespace(DeclareLaunchArgument=DeclareLaunchArgument,
                                                OpaqueFunction=OpaqueFunction),
        'launch.substitutions': types.SimpleNamespace(LaunchConfiguration=LaunchConfiguration),
        'launch_ros': types.SimpleNamespace(),
        'launch_ros.actions': types.SimpleNamespace(Node=Node),
        'ament_index_python': types.SimpleNamespace(),
        'ament_index_python.packages': types.SimpleNamespace(
            get_package_share_directory=lambda pkg: str(share) if pkg == 'chaos_patrol'
            else pytest.fail(f'unknown package {pkg}')),
    }
    saved = {k: sys.modules.get(k) for k in fakes}
    sys.modules.update(fakes)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                sys.modules.pop(k, None)
            else:
                sys.modules[k] = v


def launch(path: Path, share: Path, given: dict | None = None):
    """What ``ros2 launch`` would start from ``path`` with the arguments ``given``: the
    declared arguments (defaults, then ``given``) and the actions, opaque functions run."""
    with stand_ins(share):
        spec = importlib.util.spec_from_file_location(path.stem.replace('.', '_'), path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        desc = module.generate_launch_description()
        args = {a.name: a.default_value for a in desc.actions
                if isinstance(a, DeclareLaunchArgument)}
        unknown = set(given or {}) - set(args)
        assert not unknown, f'{path.name} declares no argument {sorted(unknown)}'
        args.update(given or {})
        context = types.SimpleNamespace(launch_configurations=dict(args))
        actions = []
        for action in desc.actions:
            if isinstance(action, OpaqueFunction):
                actions.extend(action.function(context))
            elif not isinstance(action, DeclareLaunchArgument):
                actions.append(action)
    return args, actions


def resolve(value, args: dict):
    """A LaunchConfiguration -> its argument's default (as `ros2 launch` with no args)."""
    if isinstance(value, LaunchConfiguration):
        assert value.name in args, f'LaunchConfiguration {value.name!r} is not declared'
        return args[value.name]
    return value


def node_classes():
    from chaos_patrol.link.host import BridgeConfig
    from chaos_patrol.nodes.controller_node import ControllerNodeConfig
    from chaos_patrol.nodes.reference_node import ReferenceNodeConfig
    from chaos_patrol.nodes.sim_base_node import SimBaseConfig
    return {'reference_node': ReferenceNodeConfig, 'controller_node': ControllerNodeConfig,
            'sim_base_node': SimBaseConfig, 'serial_bridge_node': BridgeConfig}


# parameters a node declares outside its config dataclass
EXTRA_PARAMETERS = {'autostart', 'frame_prefix'}


@pytest.mark.parametrize('launch_file, expected', [
    ('patrol_sim.launch.py', {'reference_node', 'controller_node', 'sim_base_node',
                              'robot_state_publisher'}),
    ('robot.launch.py', {'reference_node', 'controller_node', 'serial_bridge_node',
                         'robot_state_publisher'}),
])
def test_every_launch_node_exists_with_its_parameters(colcon_install, launch_file, expected):
    share = colcon_install / 'share' / 'chaos_patrol'
    lib = colcon_install / 'lib' / 'chaos_patrol'
    args, actions = launch(share / 'launch' / launch_file, share)
    nodes = [a for a in actions if isinstance(a, Node)]
    assert {n.kwargs['executable'] for n in nodes} == expected
    classes = node_classes()
    for node in nodes:
        kw = node.kwargs
        name = resolve(kw.get('name'), args)
        namespace = resolve(kw.get('namespace', ''), args) or '/'
        if kw['package'] == 'robot_state_publisher':
            params = {k: resolve(v, args) for p in kw['parameters'] if isinstance(p, dict)
                      for k, v in p.items()}
            for p in kw['parameters']:   # its /** block gives it frame_prefix
                if not isinstance(p, dict):
                    params.update(cfg.ros_section(cfg.load_yaml(Path(resolve(p, args))),
                                                  'robot_state_publisher', namespace))
            robot = ET.fromstring(params['robot_description'])
            links = {link.get('name') for link in robot.findall('link')}
            from chaos_patrol.ranging import SENSOR_NAMES
            assert {f'ir_{s}' for s in SENSOR_NAMES} | {'base_link'} <= links
            assert 'frame_prefix' in params
            continue
        assert kw['package'] == 'chaos_patrol'
        exe = kw['executable']
        assert (lib / exe).is_file(), f'{exe} is not installed in lib/chaos_patrol'
        assert name == exe, 'the node name is the executable name'
        got = {}
        for p in kw.get('parameters', []):
            p = resolve(p, args)
            if isinstance(p, dict):
                for key in p:
                    flat_ok = key in EXTRA_PARAMETERS or not cfg.undeclared(
                        classes[exe], cfg.nest({key: 0}))
                    assert flat_ok, f'{launch_file}: {exe}: parameter {key!r} not declared'
                continue
            path = Path(p)
            assert path.is_file(), f'{launch_file}: parameter file {p} not installed'
            got.update(cfg._flatten(cfg.ros_section(cfg.load_yaml(path), exe, namespace)))
        assert got, f'{launch_file}: {exe} gets no parameters from its files'
        # and under a namespace, as `namespace:=robot1` gives
        for p in kw.get('parameters', []):
            p = resolve(p, args)
            if not isinstance(p, dict):
                assert cfg.ros_section(cfg.load_yaml(Path(p)), exe, '/robot1')


@pytest.mark.parametrize('launch_file, node, argument, value', [
    ('robot.launch.py', 'serial_bridge_node', 'port', '/dev/serial/by-id/usb-robot'),
    ('robot.launch.py', 'serial_bridge_node', 'link_key_file', '/keys/robot.link.key'),
    ('robot.launch.py', 'reference_node', 'key_file', '/keys/patrol.key'),
    ('patrol_sim.launch.py', 'reference_node', 'key_file', '/keys/patrol.key'),
    ('robot.launch.py', 'controller_node', 'frame_prefix', 'robot1/'),
])
def test_a_launch_argument_overrides_the_file_only_when_given(colcon_install, launch_file,
                                                              node, argument, value):
    """Found in session 3: robot.launch.py passed ``port`` and ``link_key_file`` with their
    launch defaults ('/dev/ttyUSB0', '') after the parameter file, so the file's port and
    link key never reached the bridge: a robot.yaml with its link key set ran on the PUBLIC
    demo key unless the key was given again on the command line."""
    share = colcon_install / 'share' / 'chaos_patrol'

    def overrides(given):
        _, actions = launch(share / 'launch' / launch_file, share, given)
        [n] = [a for a in actions if isinstance(a, Node) and a.kwargs['executable'] == node]
        return {k: v for p in n.kwargs['parameters'] if isinstance(p, dict) for k, v in p.items()}

    assert argument not in overrides({}), 'an empty launch argument must keep the file value'
    assert overrides({argument: value})[argument] == value


def test_the_robot_launch_refuses_demo_keys_whatever_the_parameter_file_says(colcon_install):
    """Found by review: allow_demo_keys: false lived only in config/robot.yaml, so a robot
    launched with its own older parameter file (params:=...) ran on the public demo keys."""
    share = colcon_install / 'share' / 'chaos_patrol'
    for given, allowed in (({}, False), ({'allow_demo_keys': 'true'}, True)):
        _, actions = launch(share / 'launch' / 'robot.launch.py', share, given)
        for node in actions:
            if node.kwargs['executable'] in ('reference_node', 'serial_bridge_node'):
                [last] = [p for p in node.kwargs['parameters'][-1:] if isinstance(p, dict)]
                assert last['allow_demo_keys'] is allowed, node.kwargs['executable']
