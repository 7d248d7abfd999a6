"""The shipped parameter files apply under a namespace: values read back from running nodes.

Found 1 of issue 11: the files' keys were plain node names (``controller_node:``), which rcl
matches against the fully qualified name, so under ``/robot1`` every node silently ran on its
code defaults (robot.yaml's ``v_max 0.3``, ``rate 50`` and a 10 x 10 m area instead of the
robot's 0.15 m/s, 20 Hz and 4 x 3 m room).

Each node of a file is started as its own process under ``/robot1`` and asked for every
parameter the file gives it, over its ``get_parameters`` service; the answer must be the file's
value (after the later files and overrides), and most of those values are not the defaults.
"""

from __future__ import annotations


import pytest

from chaos_patrol import config as cfg
from chaos_patrol.bringup import NodeProcesses, free_domain_id

NS = 'robot1'


def node_classes():
    from chaos_patrol.link.host import BridgeConfig
    from chaos_patrol.nodes.controller_node import ControllerNodeConfig
    from chaos_patrol.nodes.reference_node import ReferenceNodeConfig
    from chaos_patrol.nodes.sim_base_node import SimBaseConfig
    return {'reference_node': ReferenceNodeConfig, 'controller_node': ControllerNodeConfig,
            'sim_base_node': SimBaseConfig, 'serial_bridge_node': BridgeConfig}


def flat(mapping, prefix=''):
    return cfg._flatten(mapping, prefix)


def read_back(domain: int, nodes: list[str], names: dict[str, list[str]], timeout=60.0):
    """Ask each running node for ``names[node]``; return {node: {name: value}}."""
    import rclpy
    from rcl_interfaces.srv import GetParameters
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import parameter_value_to_python

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    node = rclpy.create_node('param_reader', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    out = {}
    try:
        for name in nodes:
            client = node.create_client(GetParameters, f'/{NS}/{name}/get_parameters')
            assert client.wait_for_service(timeout_sec=timeout), f'{name} did not come up'
            future = client.call_async(GetParameters.Request(names=names[name]))
            executor.spin_until_future_complete(future, timeout_sec=10.0)
            assert future.done(), f'{name}: no answer'
            out[name] = {n: parameter_value_to_python(v)
                         for n, v in zip(names[name], future.result().values)}
    finally:
        executor.shutdown()
        node.destroy_node()
        context.try_shutdown()
    return out


def defaults(cls) -> dict:
    return flat(cfg.to_dict(cls()))


@pytest.mark.parametrize('files,nodes,overrides', [
    (['sim.yaml'], ['reference_node', 'controller_node', 'sim_base_node'],
     {'controller_node': ['control.controller:=pure_pursuit']}),
    (['robot.yaml'], ['reference_node', 'controller_node', 'serial_bridge_node'], {}),
    (['sim.yaml', 'example1.yaml'], ['reference_node', 'sim_base_node'], {}),
])
def test_shipped_files_apply_under_a_namespace(config_dir, tmp_path, files, nodes, overrides):
    if 'robot.yaml' in files:   # it refuses the public demo keys: the user makes the keys
        from chaos_patrol import keys
        patrol, link = tmp_path / 'patrol.key', tmp_path / 'robot.link.key'
        keys.write_new_key(patrol)
        keys.write_new_key(link)
        overrides = {**overrides, 'reference_node': [f'key_file:={patrol}'],
                     'serial_bridge_node': [f'link_key_file:={link}']}
    data = [cfg.load_yaml(config_dir / f) for f in files]
    classes = node_classes()
    expected = {}
    for name in nodes:
        merged = {}
        for d in data:
            merged.update(flat(cfg.declared_only(classes[name],
                                                 cfg.ros_section(d, name, NS))))
        for item in overrides.get(name, ()):
            key, _, value = item.partition(':=')
            merged[key] = value
        expected[name] = merged
    domain = free_domain_id(2)
    procs = NodeProcesses(nodes, [config_dir / f for f in files], domain, namespace=NS,
                          overrides=overrides, log_dir=tmp_path)
    procs.start()
    try:
        got = read_back(domain, nodes, {n: sorted(v) for n, v in expected.items()})
    finally:
        procs.stop()
    for name in nodes:
        want = {k: list(v) if isinstance(v, tuple) else v for k, v in expected[name].items()}
        assert got[name] == want, name
        changed = {k for k, v in want.items() if defaults(classes[name]).get(k) != v and
                   not (isinstance(v, list) and list(defaults(classes[name]).get(k, ())) == v)}
        assert len(changed) >= 1, f'{name}: the file sets only default values'
    if 'robot.yaml' in files:   # the values issue 11 found replaced by the defaults
        assert got['controller_node']['control.limits.v_max_mps'] == 0.15
        assert got['controller_node']['rate_hz'] == 20.0
        assert got['reference_node']['reference.area_width_m'] == 4.0
    if 'controller_node' in overrides:
        assert got['controller_node']['control.controller'] == 'pure_pursuit'


def test_every_key_of_the_shipped_files_is_declared_by_a_node(config_dir):
    """rclpy ignores a parameter no node declares: a typo would be silently dropped."""
    classes = node_classes()
    for path in sorted(config_dir.glob('*.yaml')):
        data = cfg.load_yaml(path)
        for key, block in data.items():
            params = block['ros__parameters']
            matching = [cls for name, cls in classes.items()
                        if cfg._node_key_regex(key).fullmatch(f'/{NS}/{name}')]
            assert matching, f'{path.name}: {key} applies to no node under /{NS}'
            unknown = set.intersection(*(set(cfg.undeclared(c, params)) for c in matching))
            assert not unknown, f'{path.name}: {key}: {sorted(unknown)} declared by no node'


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
    assert cfg.ros_section(data, name, namespace) == from_rcl
    assert from_rcl  # every case matches at least the /** block


def test_the_security_benchmark_evaluates_what_reference_node_runs(config_dir, tmp_path):
    """The chaotic patrol benchmarks/bench_security.py evaluates on the office is the one
    reference_node runs with config/sim.yaml and config/sim_office.yaml (the demo's files),
    read back from the running node, and it starts at sim_base_node's dock."""
    import dataclasses
    import importlib.util

    from chaos_patrol.evaluation import security as sec
    from chaos_patrol.reference import ReferenceConfig
    spec = importlib.util.spec_from_file_location(
        'bench_security', config_dir.parent / 'benchmarks' / 'bench_security.py')
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    evaluation = sec.load_config(bench.map_scenario('office', quick=False))

    files = [config_dir / 'sim.yaml', config_dir / 'sim_office.yaml']
    nodes = ['reference_node', 'sim_base_node']
    # every parameter of the reference section but the empty polygon lists, which the node
    # leaves undeclared (an empty ROS array has no type); the evaluation has none either
    empty = {k for k, v in flat(cfg.to_dict(ReferenceConfig())).items() if v == []}
    assert empty == {'map.keep_out', 'map.patrol_zones'}
    names = {'reference_node': sorted('reference.' + k
                                      for k in flat(cfg.to_dict(ReferenceConfig()))
                                      if k not in empty),
             'sim_base_node': ['initial_x_m', 'initial_y_m']}
    domain = free_domain_id(2)
    procs = NodeProcesses(nodes, files, domain, namespace=NS, log_dir=tmp_path)
    procs.start()
    try:
        got = read_back(domain, nodes, names)
    finally:
        procs.stop()
    running = cfg.build(ReferenceConfig, cfg.nest(
        {k[len('reference.'):]: v for k, v in got['reference_node'].items()}), 'reference')
    evaluated = evaluation.generator_config()
    assert not evaluated.map.keep_out and not evaluated.map.patrol_zones
    assert running.waypoint.min_distance_m == 3.0   # the overlay's legs reached the node
    # the evaluation's own: its sample spacing, the map file's full path, the dock
    assert dataclasses.replace(
        evaluated, sample_period_s=running.sample_period_s,
        map=dataclasses.replace(evaluated.map, yaml_file=running.map.yaml_file),
        start_x_m=running.start_x_m, start_y_m=running.start_y_m) == running
    assert evaluation.map_file.endswith('office.yaml') and running.map.yaml_file == 'office.yaml'
    assert list(evaluation.start()) == [got['sim_base_node']['initial_x_m'],
                                        got['sim_base_node']['initial_y_m']]
