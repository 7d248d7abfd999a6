"""The demo as the README runs it: the paper's Example 1, its report and its rosbag2 record.

Found 3 and 4 of issue 11: the demo's logs were appended across runs, and the README's Example
1 command (``--params config/sim.yaml --params config/example1.yaml``) ran the robot into
sim.yaml's obstacle while the controller reported "tracking".
"""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from chaos_patrol import bag
from chaos_patrol.bringup import ros_env

ROOT = Path(__file__).resolve().parent.parent

DURATION_S = 15.0


@pytest.fixture(scope='module')
def example1_run(tmp_path_factory, config_dir):
    out = tmp_path_factory.mktemp('report')
    (out / 'logs').mkdir()
    (out / 'logs' / 'controller_node.log').write_text('a line of an earlier run\n')
    cmd = [sys.executable, '-m', 'chaos_patrol.patrol_sim', '--duration', str(DURATION_S),
           '--params', str(config_dir / 'sim.yaml'), '--params',
           str(config_dir / 'example1.yaml'), '--out', str(out), '--settle', '5']
    proc = subprocess.run(cmd, env=ros_env(0), cwd=ROOT,
                          capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    return out, proc


def test_the_readme_example_1_command_patrols_and_reports(example1_run):
    out, proc = example1_run
    summary = json.loads((out / 'summary.json').read_text())
    assert 'tracking RMSE' in proc.stdout
    assert summary['duration_s'] >= DURATION_S - 0.5
    import numpy as np
    data = np.genfromtxt(out / 'run.csv', delimiter=',', names=True)
    # the robot stays in the example's 5 x 5 m room, clear of its walls (no obstacle inside)
    assert np.all((data['x'] > 0.15) & (data['x'] < 4.85) & (data['y'] > 0.15) &
                  (data['y'] < 4.85))
    log = (out / 'logs' / 'controller_node.log').read_text()
    assert 'earlier run' not in log and 'controller t3fpc' in log


@pytest.mark.skipif(not bag.available(), reason=bag.MISSING)
def test_the_controller_never_says_tracking_while_far_off(example1_run):
    """The paper's jumps put the robot metres behind its reference for seconds: the
    controller must say so (off the path), not "tracking"."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    out, _ = example1_run
    store = get_typestore(Stores.ROS2_JAZZY)
    states = []
    with Reader(out / 'run_bag') as reader:
        conns = [c for c in reader.connections if c.topic == '/diagnostics']
        for c, _, raw in reader.messages(connections=conns):
            for st in store.deserialize_cdr(raw, c.msgtype).status:
                values = {kv.key: kv.value for kv in st.values}
                if st.name.endswith('controller_node') and 'error_m' in values:
                    states.append((st.message, float(values['error_m'])))
    assert len(states) > DURATION_S / 2
    assert not [e for m, e in states if m == 'tracking' and e > 0.5], states
    assert any(m == 'tracking' for m, _ in states)


@pytest.mark.skipif(not bag.available(), reason=bag.MISSING)
def test_the_run_is_recorded_as_a_rosbag2_mcap_that_reads_back(example1_run):
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    out, _ = example1_run
    folder = out / 'run_bag'
    assert (folder / 'metadata.yaml').is_file()
    assert list(folder.glob('*.mcap')), list(folder.iterdir())
    counts = bag.read_counts(folder)
    # 50 Hz odometry and commands, 20 Hz reference, 10 Hz localisation, over the run
    for topic, rate in (('/odom', 50), ('/cmd_vel', 50), ('/reference/path', 20),
                        ('/pose', 10), ('/ground_truth', 50)):
        assert counts.get(topic, 0) > 0.6 * rate * DURATION_S, (topic, counts)
    for topic in ('/diagnostics', '/reference/markers', '/ir/front_left'):
        assert counts.get(topic, 0) > 0, (topic, counts)
    store = get_typestore(Stores.ROS2_JAZZY)
    with Reader(folder) as reader:
        conns = [c for c in reader.connections if c.topic == '/ground_truth']
        xs = [store.deserialize_cdr(raw, c.msgtype).pose.pose.position.x
              for c, _, raw in reader.messages(connections=conns)]
    assert len(xs) == counts['/ground_truth']
    assert all(0.0 < x < 5.0 for x in xs)       # inside the example's 5 x 5 m room
