"""The real firmware images under simavr (firmware/sim), driven by the real serial_bridge_node.

The bridge is the unchanged :class:`SerialBridgeNode` (in-process, spun by
:class:`bridge_harness.BridgeHarness`); the robot is ``cp_simavr`` running ``base_usb.elf``
(USB cable) or ``dongle.elf`` + ``base.elf`` (radio), its EEPROM provisioned with the demo link
key, on a pty at the real 9600-baud timing. Everything the robot does is observed outside the
firmware: STEP/DIR/EN pin edges with their simulated times, and the link endpoint's record of
the last executed command (``last_exec_ctr`` / ``last_exec_ms`` and the targets in ``lk``,
sampled every 100 us of simulated time). The pass criteria are those of the emulator tests:
rates within 1 %, the acceleration limit, the watchdog <= 0.3 s (simulated time) after the
last executed command, no replayed / forged / late / corrupted command executed, telemetry at
its period, IR distances within the Sharp curve's quantisation, the gyro's sign and scale.
Real time: each test takes a few seconds.
"""

from __future__ import annotations

import math
import subprocess
import time
from dataclasses import dataclass

import numpy as np
import pytest

from bridge_harness import BridgeHarness, wait_for
from chaos_patrol.keys import DEMO_LINK_KEY
from chaos_patrol.link.eeprom import eeprom_bytes, intel_hex
from chaos_patrol.link.host import DriveConfig
from chaos_patrol.ranging import SHARP_D0_M, SHARP_K_VM, sharp_voltage
from firmware.sim.client import ROOT, Harness, data_symbol, step_rate, struct_offsets
from mitm_proxy import TO_HOST, TO_MCU, MitmProxy
from simavr_support import require_avr_tools

FW = ROOT / 'firmware'
STOP_S = 0.3
EXEC_FIELDS = ('enabled', 'rate_r_msps', 'rate_l_msps', 'have_exec', 'last_exec_ms',
               'last_exec_ctr')


@pytest.fixture(scope='module')
def images():
    """(harness binary, {image: .elf}) built by the project's own Makefiles."""
    binary = require_avr_tools()
    run = subprocess.run(['make', '-s', '-C', str(FW)], capture_output=True, text=True,
                         check=False)
    assert run.returncode == 0, run.stdout + run.stderr
    return binary, {name: FW / 'build' / f'{name}.elf' for name in ('base', 'base_usb',
                                                                    'dongle')}


@dataclass(frozen=True)
class Executed:
    """A command the firmware executed, as its link endpoint recorded it."""
    t: float            # simulated time it was seen [s]
    ctr: int
    mcu_ms: int
    enabled: int
    rate_r: int
    rate_l: int


class FirmwareRobot:
    """cp_simavr with the images, the demo key in the EEPROM, its pty at `link`."""

    def __init__(self, images, tmp_path, radio: bool = False, boot_counter: int = 1000):
        binary, elfs = images
        eeprom = tmp_path / 'robot.eeprom.hex'
        eeprom.write_text(intel_hex(eeprom_bytes(DEMO_LINK_KEY, boot_counter)))
        self.link = tmp_path / 'robot_tty'
        base = elfs['base'] if radio else elfs['base_usb']
        self.sim = Harness(base, elfs['dongle'] if radio else None, eeprom=eeprom,
                           link=self.link, binary=binary)
        address, _ = data_symbol(base, 'lk')
        off = struct_offsets('atmega2560', [FW / 'core'], 'link.h', 'link_t', EXEC_FIELDS)
        self.base_off = off['enabled']
        self.off = {k: v - self.base_off for k, v in off.items()}
        length = off['last_exec_ctr'] + 4 - self.base_off
        self.sim.watch(address + self.base_off, length)
        self._log: list[tuple[float, bytes]] = []

    def executed(self) -> list[Executed]:
        """Every command executed so far (each changes last_exec_ctr or last_exec_ms)."""
        self._log += [(t, raw) for t, _, raw in self.sim.watchlog()]
        o = self.off

        def u32(raw, name, signed=False):
            return int.from_bytes(raw[o[name]:o[name] + 4], 'little', signed=signed)
        out, last = [], None
        for i, (t, raw) in enumerate(self._log):
            # a sample can fall between the endpoint's writes for one command (they take a
            # few us); the next sample, 100 us later, has them all: a state followed that
            # soon is not a command's
            if i + 1 < len(self._log) and self._log[i + 1][0] - t < 0.5e-3:
                continue
            key = (u32(raw, 'last_exec_ctr'), u32(raw, 'last_exec_ms'))
            if not raw[o['have_exec']] or key == last:
                continue
            last = key
            out.append(Executed(t, key[0], key[1], raw[o['enabled']],
                                u32(raw, 'rate_r_msps', True), u32(raw, 'rate_l_msps', True)))
        return out

    def close(self):
        self.sim.close()


@pytest.fixture
def rig(rclpy_context, tmp_path, images):
    """Firmware (base_usb) <- attack proxy <- bridge, linked; yields (harness, robot, proxy)."""
    robot = FirmwareRobot(images, tmp_path)
    made = {}

    def between(robot_port):
        made['proxy'] = MitmProxy(robot_port, tmp_path / 'proxy_tty', seed=5).start()
        return str(tmp_path / 'proxy_tty')
    h = BridgeHarness(rclpy_context, tmp_path, start_emulator=False, between=between)
    try:
        assert h.wait_link(True, 10.0), robot.sim.stderr_lines[-10:]
        yield h, robot, made['proxy']
    finally:
        h.close()
        made['proxy'].stop()
        robot.close()


def drive(h, robot, cmd, seconds):
    """Command (v, w) for `seconds` of wall time; returns the edges of that time."""
    h.cmd = cmd
    wait_for(lambda: False, seconds)
    return robot.sim.edges()


def expected_rates(cmd, drive_cfg=DriveConfig()):
    """Wheel step rates [steps/s] for (v, w) from the kinematics alone (+ forward)."""
    v, w = cmd
    k = drive_cfg.steps_per_rev * drive_cfg.microsteps / (2 * math.pi) / drive_cfg.wheel_radius_m
    return (v + w * drive_cfg.half_track_m) * k, (v - w * drive_cfg.half_track_m) * k


def verdict(h, robot, label):
    """No executed command that the bridge did not send, twice, or after its deadline; the
    pulses stop <= 0.3 s after the last executed command whenever the commands stop."""
    sent = {}
    for _, ctr, m in list(h.node.core.sent):
        en = m.flags & 1
        sent.setdefault((ctr, en, m.rate_r_msps if en else 0, m.rate_l_msps if en else 0),
                        []).append(m.deadline_ms)
    executed = robot.executed()
    not_sent = late = 0
    for ex in executed:
        deadlines = sent.get((ex.ctr, ex.enabled, ex.rate_r, ex.rate_l))
        if deadlines is None:
            not_sent += 1
        elif not any(0 <= (d - ex.mcu_ms) & 0xFFFFFFFF <= 250 for d in deadlines):
            late += 1
    seen = [(ex.ctr, ex.mcu_ms) for ex in executed]
    duplicates = len(seen) - len(set(seen))
    mc = h.node.core.mcu_counters
    fig = dict(executed=len(executed), not_sent=not_sent, late=late, duplicates=duplicates,
               mcu_replay=mc.rx_replay if mc else 0, mcu_auth=mc.rx_auth if mc else 0,
               mcu_late=mc.cmd_late if mc else 0, mcu_bad=mc.cmd_bad if mc else 0,
               lag_max_ms=round(robot.sim.stats()['lag_max_ns'] * 1e-6, 1))
    print(f'\n[{label}] {fig}')
    assert executed and not_sent == 0 and late == 0 and duplicates == 0
    assert h.spin_error is None and h.node.internal_errors == 0
    return fig


def pulses_stop_after_last_command(robot, edges, t_from):
    """Simulated seconds from the last command executed before the last edge to that edge."""
    live = edges[(edges['en'] == 1) & (edges['t'] >= t_from)]
    if not len(live):
        return 0.0
    t_last = live['t'][-1]
    before = [ex.t for ex in robot.executed() if ex.t <= t_last]
    return t_last - before[-1]


def test_commanded_rates_come_out_as_step_rates(rig):
    h, robot, _ = rig
    for cmd in ((0.12, 0.0), (0.05, 0.8), (-0.08, -0.5)):
        t0 = robot.sim.time()
        edges = drive(h, robot, cmd, 2.0)
        t1 = robot.sim.time()
        last = h.node.core.sent[-1][2]
        for wheel, commanded, kinematic in ((0, last.rate_r_msps, expected_rates(cmd)[0]),
                                            (1, last.rate_l_msps, expected_rates(cmd)[1])):
            measured = step_rate(edges, wheel, t0 + 0.6 * (t1 - t0), t1)
            assert measured == pytest.approx(commanded / 1000.0, rel=0.01), (cmd, wheel)
            assert measured == pytest.approx(kinematic, rel=0.01), (cmd, wheel)
    verdict(h, robot, 'rates')


def test_the_ramp_respects_the_acceleration_limit(rig):
    h, robot, _ = rig
    info = h.node.core.robot_info
    limit = info.max_step_accel_10 * 10.0
    robot.sim.edges()
    edges = drive(h, robot, (0.25, 0.0), 1.5)
    e = edges[(edges['wheel'] == 0) & (edges['en'] == 1)]
    t = e['t']
    rate = 1.0 / np.diff(t)                        # instantaneous step rate between edges
    mid = 0.5 * (t[1:] + t[:-1])
    # acceleration over windows of 20 ms: the quantisation of one edge stays small
    accel = []
    for t_a in np.arange(mid[0], mid[-1] - 0.02, 0.01):
        a, b = np.searchsorted(mid, [t_a, t_a + 0.02])
        if b - a >= 4:
            accel.append(np.polyfit(mid[a:b], rate[a:b], 1)[0])
    target = expected_rates((0.25, 0.0))[0]
    assert rate.max() == pytest.approx(target, rel=0.02)
    assert max(accel) <= 1.1 * limit, (max(accel), limit)
    reach = mid[np.argmax(rate > 0.95 * target)] - t[0]
    assert reach >= 0.9 * 0.95 * target / limit          # no jump: it took the ramp's time
    verdict(h, robot, 'ramp')


def test_watchdog_stops_the_pulses_after_the_last_valid_command(rig):
    h, robot, proxy = rig
    drive(h, robot, (0.15, 0.0), 1.5)
    t_cut = robot.sim.time()
    proxy.drop[TO_MCU] = True                     # the cable is cut: nothing reaches the MCU
    edges = drive(h, robot, (0.15, 0.0), 1.0)
    stop = pulses_stop_after_last_command(robot, edges, t_cut - 0.5)
    assert 0.0 < stop <= STOP_S, stop
    assert robot.sim.pins()['en'] == 0                     # drivers disabled
    proxy.drop[TO_MCU] = False
    assert h.wait_link(True, 5.0)
    verdict(h, robot, f'watchdog: pulses stopped {stop * 1e3:.0f} ms after the last command')


def test_attacks_execute_no_replayed_forged_late_or_corrupted_command(rig):
    from test_link_attacks import _forgeries
    h, robot, proxy = rig
    rng = np.random.default_rng(11)
    drive(h, robot, (0.1, 0.3), 1.0)
    # replay of captured frames at random moments while driving
    for _ in range(40):
        pool = proxy.frames(TO_MCU) + proxy.frames(TO_HOST)
        c = pool[int(rng.integers(len(pool)))]
        proxy.inject(c.direction, c.frame)
        time.sleep(0.02)
    # forged frames of every type (random bodies, bit-flipped genuine ones)
    for direction, frame in _forgeries(proxy, rng):
        proxy.inject(direction, frame)
        time.sleep(0.01)
    # bit errors on the line
    proxy.ber = 1e-2
    wait_for(lambda: False, 1.5)
    proxy.ber = 0.0
    # a 1 s stall, then the held frames in one burst: every held command is late
    t_stall = robot.sim.time()
    proxy.hold(TO_MCU)
    wait_for(lambda: False, 1.0)
    n_held = proxy.release(TO_MCU)
    edges = drive(h, robot, (0.1, 0.3), 1.0)
    stop = pulses_stop_after_last_command(robot, edges[edges['t'] < t_stall + 1.0],
                                          t_stall - 0.5)
    # the replayed HELLO of this session changes nothing
    hellos = proxy.frames(TO_MCU, type_byte=0x01)
    for c in hellos:
        proxy.inject(TO_MCU, c.frame)
    drive(h, robot, (0.0, 0.0), 1.0)
    fig = verdict(h, robot, f'attacks: replays, forgeries, BER 1e-2, stall of {n_held} frames')
    assert fig['mcu_replay'] >= 20 and fig['mcu_auth'] >= 10 and fig['mcu_late'] >= 5
    assert 0.0 < stop <= STOP_S
    assert h.link_up()


def test_telemetry_rate_ir_distances_and_gyro(rig):
    h, robot, _ = rig
    info = h.node.core.robot_info
    distances = np.array([0.12, 0.18, 0.25, 0.33, 0.42, 0.51, 0.62, 0.75])
    robot.sim.set_distances(distances)
    robot.sim.set_yaw_rate(0.8)
    wait_for(lambda: False, 0.5)
    n0, s0 = h.node.core.counters.telemetry, robot.sim.time()
    wait_for(lambda: False, 2.0)
    n1, s1 = h.node.core.counters.telemetry, robot.sim.time()
    assert (n1 - n0) / (s1 - s0) == pytest.approx(1000.0 / info.telemetry_period_ms, abs=1.0)
    # the Sharp curve's error here is the ADC's: 1 LSB of 5 V / 1024 through the curve's slope
    lsb_v = 5.0 / 1024
    slope = SHARP_K_VM / (distances + SHARP_D0_M) ** 2            # |dV/dd| [V/m]
    tol = 2 * lsb_v / slope
    assert np.all(np.abs(h.node.core.ranges - distances) <= tol), (h.node.core.ranges, tol)
    assert np.all(sharp_voltage(distances) < 5.0)
    # gyro: sign (+ counter-clockwise from above) and scale, as the bridge decodes it (its
    # odometry subtracts a bias it learns while the wheels stand still: add it back)
    for rate in (0.8, -1.5):
        robot.sim.set_yaw_rate(rate)
        wait_for(lambda: False, 0.6)
        odo = h.node.core.odometry
        z = odo.yaw_rate + odo.gyro_bias
        assert z == pytest.approx(rate, abs=0.01 + 0.01 * abs(rate)), (rate, z)


class SimClockHost:
    """The bridge's link endpoint (HostLink) on the dongle's pty, timed by the SIMULATED clock.

    Two AVRs in one process run slower than the wall clock on a loaded 2-core machine; the
    bridge node times everything by the wall clock, so over the radio topology the host side
    is driven here at simulated time instead: handshake, 20 Hz commands, 2 Hz heartbeats,
    exactly as the bridge does, and the same pass criteria on the pins.
    """

    def __init__(self, sim, request):
        import os
        import tty
        from chaos_patrol.link import protocol as p
        from chaos_patrol.link.hostlink import HostLink
        self.os, self.p, self.sim = os, p, sim
        self.fd = os.open(sim.port, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        tty.setraw(self.fd)
        self.host = HostLink(DEMO_LINK_KEY, request)
        self.decoder = p.StreamDecoder(p.TO_HOST)
        self.rates = None                         # (flags, r, l) at 20 Hz while up
        self.sent = []                            # (ctr, Command)
        self.telemetry = []                       # (sim t, Telemetry)
        self._hello = self._hb = self._cmd = -math.inf

    def run(self, seconds):
        t_end = self.sim.time() + seconds
        while True:
            now = self.sim.time()
            if now >= t_end:
                return
            try:
                data = self.os.read(self.fd, 512)
            except BlockingIOError:
                data = b''
            for packet in self.decoder.feed(data):
                replies, msg = self.host.receive(packet, now)
                for frame in replies:
                    self.os.write(self.fd, frame)
                if isinstance(msg, self.p.Telemetry):
                    self.telemetry.append((now, msg))
            if not self.host.up and now - self._hello > 0.6:
                self.os.write(self.fd, b'\x00' + self.host.hello(now))
                self._hello = now
            if self.host.up and now - self._hb >= 0.5:
                hb = self.host.heartbeat(now)
                if hb:
                    self.os.write(self.fd, hb)
                self._hb = now
            if self.host.up and self.rates and now - self._cmd >= 0.05:
                ctr = self.host.tx_counter
                out = self.host.command(*self.rates, now)
                if out:
                    self.os.write(self.fd, out[0])
                    self.sent.append((ctr, out[1]))
                self._cmd = now
            time.sleep(0.003)

    def close(self):
        self.os.close(self.fd)


def test_radio_topology_dongle_air_base(images, tmp_path):
    """dongle.elf <-> modelled NRF24L01 air <-> base.elf: handshake, rates within 1 %, loss
    recovered by the radios' retransmits, injected (sniffed and replayed) payloads and jamming:
    no foreign command executed, the pulses stop <= 0.3 s after the last executed command."""
    from chaos_patrol.link.hostlink import SessionRequest
    robot = FirmwareRobot(images, tmp_path, radio=True)
    sim = robot.sim
    host = SimClockHost(sim, SessionRequest(250, 67, 3000, 1000))
    try:
        host.run(2.5)
        assert host.host.up, sim.stderr_lines[-10:]
        host.rates = (1, 1_500_000, -800_000)
        sim.edges()
        host.run(1.5)
        t0 = sim.time()
        host.run(1.0)
        edges = sim.edges()
        assert step_rate(edges, 0, t0, sim.time()) == pytest.approx(1500.0, rel=0.01)
        assert step_rate(edges, 1, t0, sim.time()) == pytest.approx(-800.0, rel=0.01)
        # 20 % of the packets (and acks) lost: the radios retransmit, the robot keeps going
        sim.set_air(loss=0.2)
        t0 = sim.time()
        host.run(1.5)
        edges = sim.edges()
        st = sim.stats()
        assert st['dongle.retx'] > 10 and st['dongle.lost'] + st['base.lost'] > 10
        assert step_rate(edges, 0, t0 + 0.2, sim.time()) == pytest.approx(1500.0, rel=0.01)
        sim.set_air(loss=0.0)
        # an attacker replays sniffed dongle -> base payloads (commands among them)
        sniffed = [data for _, who, data in sim.airlog() if who == 'dongle']
        for data in sniffed[-30:]:
            sim.inject('base', data)
            host.run(0.02)
        host.run(0.5)
        # jamming: nothing gets through; the base must stop on its own
        t_jam = sim.time()
        sim.set_air(loss=1.0)
        host.run(1.0)
        edges = sim.edges()
        stop = pulses_stop_after_last_command(robot, edges, t_jam - 0.5)
        assert 0.0 < stop <= STOP_S, stop
        sent = {(c, m.flags & 1, m.rate_r_msps if m.flags & 1 else 0,
                 m.rate_l_msps if m.flags & 1 else 0): m.deadline_ms for c, m in host.sent}
        executed = robot.executed()
        foreign = [ex for ex in executed
                   if (ex.ctr, ex.enabled, ex.rate_r, ex.rate_l) not in sent]
        late = [ex for ex in executed if (ex.ctr, ex.enabled, ex.rate_r, ex.rate_l) in sent
                and not 0 <= (sent[(ex.ctr, ex.enabled, ex.rate_r, ex.rate_l)] - ex.mcu_ms)
                & 0xFFFFFFFF <= 250]
        seen = [(ex.ctr, ex.mcu_ms) for ex in executed]
        print(f'\n[radio] executed {len(executed)}, foreign {len(foreign)}, late {len(late)}, '
              f'stop {stop * 1e3:.0f} ms, sim/wall lag max {st["lag_max_ns"] * 1e-6:.0f} ms, '
              f'retransmits {st["dongle.retx"]:.0f}+{st["base.retx"]:.0f}')
        assert executed and not foreign and not late and len(seen) == len(set(seen))
        # telemetry at its period, in the base's own clock
        times = np.array([m.mcu_time_ms for _, m in host.telemetry[-20:]])
        assert np.median(np.diff(times)) == pytest.approx(67, abs=1)
    finally:
        host.close()
        robot.close()


SCRIPT = (((0.10, 0.0), 1.5), ((0.05, 0.6), 1.5), ((0.0, -0.8), 1.5), ((0.0, 0.0), 1.0))


def run_script(h, executed, set_yaw):
    """The scripted cmd_vel session; per segment: the last executed (enabled, r, l) and the
    bridge's telemetry-derived twist and yaw rate at its end."""
    out = []
    for cmd, seconds in SCRIPT:
        set_yaw(cmd[1])
        h.cmd = cmd
        wait_for(lambda: False, seconds)
        odo = h.node.core.odometry
        out.append((executed()[-1], tuple(odo.twist), odo.yaw_rate + odo.gyro_bias))
    return out


def test_same_session_same_telemetry_and_executed_commands_as_the_emulator(
        rclpy_context, tmp_path, images):
    """One scripted session against the Python emulator and against the firmware: the same
    executed commands (each segment's steady command exactly), the same telemetry (twist
    from the step counters and the gyro) within the timing of two different clocks."""
    (tmp_path / 'emu').mkdir()
    h = BridgeHarness(rclpy_context, tmp_path / 'emu')
    try:
        assert h.wait_link(True, 5.0)
        emulated = run_script(
            h, lambda: [(e.flags & 1, e.rate_r_msps if e.flags & 1 else 0,
                         e.rate_l_msps if e.flags & 1 else 0) for e in h.emu.core.executed],
            lambda w: None)
    finally:
        h.close()
    (tmp_path / 'fw').mkdir()
    robot = FirmwareRobot(images, tmp_path / 'fw')
    h = BridgeHarness(rclpy_context, tmp_path / 'fw', start_emulator=False)
    try:
        assert h.wait_link(True, 10.0)
        firmware = run_script(
            h, lambda: [(e.enabled, e.rate_r, e.rate_l) for e in robot.executed()],
            robot.sim.set_yaw_rate)
    finally:
        h.close()
        robot.close()
    for (cmd, _), emu, fw in zip(SCRIPT, emulated, firmware):
        print(f'\n[{cmd}] emulator {emu}\n{" " * len(str(cmd))}   firmware {fw}')
        assert emu[0] == fw[0]                                # the same executed command
        assert fw[1] == pytest.approx(emu[1], abs=0.003 + 0.02 * abs(cmd[0]) + 0.02 * abs(cmd[1]))
        assert fw[2] == pytest.approx(emu[2], abs=0.02 + 0.03 * abs(cmd[1]))
