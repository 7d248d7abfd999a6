"""Ctrl-C and SIGTERM on a driving robot: every node through its real entry point.

Found 3 of issue 11: in 3 of 4 SIGINTs to a driving controller_node no zero command reached a
subscriber (rclpy's handler shut the context down before the node's zero was published), and a
SIGINT during message conversion killed it with ``RuntimeError: Unable to convert call
argument '0' to Python object`` from ``take_message`` (7 of 10 with a heavy Path stream).

Each node runs as its own process, started the way its console script (setup.py
``entry_points``) starts it, under a namespace with the shipped parameter file. A subscriber
in this process must see the zero command (controller_node, and the emulated MCU behind
serial_bridge_node) and each node's final status on /diagnostics; the process must exit with
code 0 and print no traceback.
"""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from chaos_patrol.bringup import ros_env

ROOT = Path(__file__).resolve().parent.parent
NS = 'robot1'


def entry_point(executable: str) -> tuple[str, str]:
    """(module, function) of a console script, read from setup.py."""
    text = (ROOT / 'setup.py').read_text()
    m = re.search(rf"'{executable} = ([\w.]+):(\w+)'", text)
    assert m, f'{executable} is not a console script in setup.py'
    return m.group(1), m.group(2)


def start(executable: str, params_file: Path, domain: int, *more_files: Path
          ) -> subprocess.Popen:
    """Start an executable as its console script does: ``sys.exit(module.main())``."""
    module, func = entry_point(executable)
    code = f'import sys; from {module} import {func}; sys.exit({func}())'
    cmd = [sys.executable, '-c', code, '--ros-args', '--params-file', str(params_file)]
    for path in more_files:
        cmd += ['--params-file', str(path)]
    cmd += ['-r', f'__ns:=/{NS}']
    return subprocess.Popen(cmd, env=ros_env(domain), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, start_new_session=True)


class Probe:
    """A test-side node under the namespace: fake peers and a listener."""

    def __init__(self, domain: int):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node('shutdown_probe', namespace=f'/{NS}',
                                      context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.final: dict[str, tuple[int, str]] = {}
        from diagnostic_msgs.msg import DiagnosticArray
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 50)

    def _on_diag(self, msg) -> None:
        for st in msg.status:
            level = st.level if isinstance(st.level, int) else int.from_bytes(st.level, 'little')
            if st.message.startswith('shut down'):
                self.final[st.name] = (level, st.message)

    def spin_until(self, predicate, timeout: float, tick=None) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if tick is not None:
                tick()
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.02)
        return bool(predicate())

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()


@pytest.fixture
def domain():
    from chaos_patrol.bringup import free_domain_id
    return free_domain_id(3)


@pytest.fixture
def probe(domain):
    p = Probe(domain)
    yield p
    p.close()


def stop(proc: subprocess.Popen, sig: int, probe: Probe, name: str, tick=None) -> str:
    """Send ``sig``; wait for the exit while spinning; return the process output."""
    proc.send_signal(sig)
    probe.spin_until(lambda: proc.poll() is not None and f'{NS}/{name}' in probe.final,
                     10.0, tick)
    try:
        out, _ = proc.communicate(timeout=5.0)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
        pytest.fail(f'{name} did not exit after signal {sig}:\n{out.decode()}')
    return out.decode(errors='replace')


def assert_clean_exit(proc, out: str, probe: Probe, name: str) -> None:
    assert proc.returncode == 0, out
    assert 'Traceback' not in out and 'RuntimeError' not in out, out
    assert f'{NS}/{name}' in probe.final, (probe.final, out)
    assert probe.final[f'{NS}/{name}'][0] == 3, probe.final   # STALE: it will not update


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM, signal.SIGINT])
def test_controller_node_sends_a_zero_command_on_a_signal(probe, domain, config_dir, sig):
    from geometry_msgs.msg import TwistStamped
    from nav_msgs.msg import Odometry, Path

    from chaos_patrol.nodes.common import odometry_msg, path_msg

    cmds = []
    probe.node.create_subscription(TwistStamped, 'cmd_vel', lambda m: cmds.append(
        (m.twist.linear.x, m.twist.angular.z)), 50)
    odom = probe.node.create_publisher(Odometry, 'odom', 10)
    path = probe.node.create_publisher(Path, 'reference/path', 10)
    proc = start('controller_node', config_dir / 'sim.yaml', domain)
    pose = (2.0, 2.0, 0.0)

    def feed():
        # a heavy Path stream (2000 poses) keeps the node converting messages
        now = probe.node.get_clock().now()
        t = now.nanoseconds * 1e-9
        times = t + 0.002 * np.arange(2000)
        pts = np.column_stack([pose[0] + 0.5 + 0.1 * (times - t), np.full(2000, pose[1])])
        stamp = now.to_msg()
        odom.publish(odometry_msg(stamp, pose, (0.0, 0.0), 'odom', 'base_link',
                                  1e-4, 1e-4, 1e-4, 1e-4))
        path.publish(path_msg(stamp, 'odom', times, pts))
    try:
        assert probe.spin_until(lambda: any(abs(v) > 0.01 for v, _ in cmds[-5:]), 30.0,
                                feed), 'controller_node never drove'
    finally:
        out = stop(proc, sig, probe, 'controller_node', feed)
    # the zero was acknowledged before the node's final status: it is in the probe's queue, but
    # the probe may have taken the status first
    probe.spin_until(lambda: bool(cmds) and cmds[-1] == (0.0, 0.0), 2.0)
    assert cmds[-1] == (0.0, 0.0), cmds[-5:]
    assert_clean_exit(proc, out, probe, 'controller_node')


def test_reference_node_stops_cleanly(probe, domain, config_dir):
    from nav_msgs.msg import Odometry, Path

    from chaos_patrol.nodes.common import odometry_msg

    from geometry_msgs.msg import PoseWithCovarianceStamped

    from chaos_patrol.nodes.common import pose_msg

    paths = []
    probe.node.create_subscription(Path, 'reference/path', paths.append, 10)
    odom = probe.node.create_publisher(Odometry, 'odom', 10)
    located = probe.node.create_publisher(PoseWithCovarianceStamped, 'pose', 10)

    def feed():   # the robot at (2, 3) in map: odometry and a localised pose
        stamp = probe.node.get_clock().now().to_msg()
        odom.publish(odometry_msg(stamp, (0.0, 0.0, 0.0), (0.0, 0.0), 'odom', 'base_link',
                                  1e-4, 1e-4, 1e-4, 1e-4))
        located.publish(pose_msg(stamp, 'map', (2.0, 3.0, 0.0), 1e-4, 1e-4))
    proc = start('reference_node', config_dir / 'sim.yaml', domain)
    try:
        assert probe.spin_until(lambda: len(paths) > 3, 30.0, feed)
    finally:
        out = stop(proc, signal.SIGINT, probe, 'reference_node')
    assert_clean_exit(proc, out, probe, 'reference_node')


def test_sim_base_node_stops_the_wheels_cleanly(probe, domain, config_dir):
    from geometry_msgs.msg import TwistStamped
    from nav_msgs.msg import Odometry

    truth = []
    probe.node.create_subscription(Odometry, 'ground_truth', truth.append, 50)
    cmd = probe.node.create_publisher(TwistStamped, 'cmd_vel', 10)

    def feed():
        msg = TwistStamped()
        msg.header.stamp = probe.node.get_clock().now().to_msg()
        msg.twist.linear.x = 0.2
        cmd.publish(msg)
    proc = start('sim_base_node', config_dir / 'sim.yaml', domain)
    try:
        assert probe.spin_until(lambda: truth and truth[-1].twist.twist.linear.x > 0.1, 30.0,
                                feed)
    finally:
        out = stop(proc, signal.SIGTERM, probe, 'sim_base_node')
    assert_clean_exit(proc, out, probe, 'sim_base_node')


def test_serial_bridge_node_disables_the_motors_on_a_signal(probe, domain, config_dir,
                                                            tmp_path):
    from geometry_msgs.msg import TwistStamped

    from chaos_patrol.link.emulator import make_emulator

    from chaos_patrol import keys
    link = str(tmp_path / 'robot_tty')
    key_file = keys.write_new_key(tmp_path / 'robot.link.key')   # robot.yaml refuses the demo key
    emu = make_emulator(link_path=link, seed=0, pose=(1.0, 1.0, 0.0),
                        link_key=keys.load_key(key_file)).start()
    cmd = probe.node.create_publisher(TwistStamped, 'cmd_vel', 10)

    def feed():
        msg = TwistStamped()
        msg.header.stamp = probe.node.get_clock().now().to_msg()
        msg.twist.linear.x = 0.1
        cmd.publish(msg)

    def driving():
        ex = list(emu.core.executed)
        return bool(ex) and ex[-1].rate_r_msps != 0 and ex[-1].flags & 1
    port = tmp_path / 'port.yaml'   # -p cannot override a value of the file's node block
    port.write_text(f'/{NS}/serial_bridge_node:\n  ros__parameters:\n    port: {link}\n'
                    f'    link_key_file: {key_file}\n')
    proc = start('serial_bridge_node', config_dir / 'robot.yaml', domain, port)
    try:
        if not probe.spin_until(driving, 30.0, feed):
            out = stop(proc, signal.SIGINT, probe, 'serial_bridge_node')
            pytest.fail(f'the bridge never drove the motors:\n{out}')
        out = stop(proc, signal.SIGINT, probe, 'serial_bridge_node', feed)
        last = emu.core.executed[-1]
        assert (last.rate_r_msps, last.rate_l_msps) == (0, 0) and not last.flags & 1, last
        assert not emu.core.enabled
    finally:
        if proc.poll() is None:
            proc.kill()
        emu.stop()
    assert_clean_exit(proc, out, probe, 'serial_bridge_node')
