"""Shared set-up of the bridge tests: the emulated robot on a pty and the bridge in-process.

Each test process uses its own ROS domain (from its pid) and localhost discovery, so test
runs on one machine do not hear each other.
"""

from __future__ import annotations

import math
import os
import threading
import time
from dataclasses import dataclass, field

os.environ.setdefault('ROS_DOMAIN_ID', str(10 + os.getpid() % 90))
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

import rclpy  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import TwistStamped  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import Imu, Range  # noqa: E402

from chaos_patrol.link.emulator import (EmulatorConfig, LinkFaults,  # noqa: E402
                                        make_emulator)
from chaos_patrol.nodes.serial_bridge_node import SerialBridgeNode  # noqa: E402


def wait_for(predicate, timeout: float, period: float = 0.01) -> bool:
    """Poll ``predicate`` until it is true or ``timeout`` seconds passed; return its value."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(period)
    return bool(predicate())


@dataclass
class Received:
    """What the probe node heard, with monotonic arrival times."""

    odom: list = field(default_factory=list)
    imu: list = field(default_factory=list)
    diag: list = field(default_factory=list)     # (t, level, message, values dict)
    ranges: dict = field(default_factory=dict)   # sensor name -> last Range


class BridgeHarness:
    """Emulator + bridge node + a probe node that commands and listens, spun in a thread."""

    def __init__(self, context, tmp_path, faults: LinkFaults | None = None,
                 params: dict | None = None, pose=(1.0, 1.0, 0.0), ranging=None, robot=None,
                 emulator_config=None, seed: int = 0, start_emulator: bool = True):
        self.link = str(tmp_path / 'robot_tty')
        self.emu = make_emulator(robot_params=robot, ranging_config=ranging,
                                 config=emulator_config or EmulatorConfig(), faults=faults,
                                 link_path=self.link, seed=seed, pose=pose)
        if start_emulator:
            self.emu.start()
        overrides = [Parameter('port', value=self.link)]
        for name, value in (params or {}).items():
            overrides.append(Parameter(name, value=value))
        self.node = SerialBridgeNode(context=context, parameter_overrides=overrides)
        self.probe = rclpy.create_node('bridge_probe', context=context)
        self.rx = Received()
        self._lock = threading.Lock()
        self.cmd = None                       # (v, w) published at 20 Hz, None = silent
        self.pub_cmd = self.probe.create_publisher(TwistStamped, 'cmd_vel', 10)
        self.probe.create_subscription(Odometry, 'odom', self._on_odom, 50)
        self.probe.create_subscription(Imu, 'imu', self._on_imu, 50)
        self.probe.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 50)
        for name in ('front_left', 'front_right'):
            self.probe.create_subscription(Range, f'ir/{name}',
                                           lambda m, n=name: self._on_range(n, m), 10)
        self.probe.create_timer(0.05, self._publish_cmd)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.probe)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self.spin_error: BaseException | None = None
        self._thread.start()

    def _spin(self):
        try:
            self.executor.spin()
        except BaseException as exc:          # the test fails on it (node never exits)
            self.spin_error = exc

    def _publish_cmd(self):
        if self.cmd is None:
            return
        msg = TwistStamped()
        msg.header.stamp = self.probe.get_clock().now().to_msg()
        msg.twist.linear.x, msg.twist.angular.z = float(self.cmd[0]), float(self.cmd[1])
        self.pub_cmd.publish(msg)

    def _on_odom(self, msg):
        with self._lock:
            self.rx.odom.append((time.monotonic(), msg))

    def _on_imu(self, msg):
        with self._lock:
            self.rx.imu.append((time.monotonic(), msg))

    def _on_diag(self, msg):
        for st in msg.status:
            if st.name.endswith('serial_bridge_node'):
                values = {kv.key: kv.value for kv in st.values}
                with self._lock:
                    self.rx.diag.append((time.monotonic(), st.level, st.message, values))

    def _on_range(self, name, msg):
        with self._lock:
            self.rx.ranges[name] = msg

    # ------------------------------------------------------------------ helpers
    def last_diag(self):
        """The last diagnostics (t, level, message, values) or None."""
        with self._lock:
            return self.rx.diag[-1] if self.rx.diag else None

    def link_up(self) -> bool:
        """The bridge's own view of the link."""
        return self.node.core.link_up

    def wait_link(self, up: bool = True, timeout: float = 5.0) -> bool:
        """Wait until the bridge reports the link (and the handshake) up, or down."""
        if up:
            return wait_for(lambda: self.node.core.link_up and
                            self.node.core.robot_info is not None, timeout)
        return wait_for(lambda: not self.node.core.link_up, timeout)

    def diag_link_up(self):
        """link_up as last reported on /diagnostics (None if nothing yet)."""
        d = self.last_diag()
        return None if d is None else d[3].get('link_up') == 'True'

    def moving(self) -> bool:
        """True if the emulated wheels are turning."""
        return bool(max(abs(r) for r in self.emu.core.sim.pulse_rates) > 1e-6)

    def executed_matches_sent(self) -> tuple[int, int]:
        """Check every command the MCU executed against what the bridge sent.

        Returns (executed, mismatches): a mismatch is an executed command whose sequence
        number and content are not exactly one the bridge sent (a corrupted frame acted on).
        """
        sent = {}
        for _, seq, msg in list(self.node.core.sent):
            sent.setdefault(seq, set()).add((msg.flags, msg.rate_r_msps, msg.rate_l_msps))
        bad = 0
        executed = list(self.emu.core.executed)
        for ex in executed:
            if (ex.flags, ex.rate_r_msps, ex.rate_l_msps) not in sent.get(ex.seq, ()):
                bad += 1
        return len(executed), bad

    def close(self):
        """Stop everything (the bridge is shut down the way run_node does it)."""
        self.cmd = None
        self.executor.shutdown(timeout_sec=2.0)
        self._thread.join(timeout=2.0)
        self.node.on_exit()
        self.node.destroy_node()
        self.probe.destroy_node()
        self.emu.stop()


def pose_distance(a, b) -> float:
    """Planar distance between two poses (x, y, ...)."""
    return math.hypot(a[0] - b[0], a[1] - b[1])
