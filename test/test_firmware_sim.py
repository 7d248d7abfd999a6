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
from firmware.sim.client import (ROOT, Harness, SimulatedHost, data_symbol, measure_step_jitter,
                                 step_rate, struct_offsets)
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


def steady(robot, min_s: float, timeout_s: float, poll=None, max_gap: float = 0.12):
    """Wait until the firmware has executed the same enabled command without a gap for
    `min_s` of simulated time; returns (t0, t1, (r, l) msps) of that run.

    The bridge times its commands by the wall clock: on a loaded machine a starved test
    process sends some too late, and the firmware rightly refuses them and stops. What is
    checked here is the firmware's answer to the commands it executed, so the rates are
    measured over a run of executed commands (gaps < `max_gap`, inside the watchdog)."""
    deadline = time.monotonic() + timeout_s
    since = robot.sim.time()
    while True:
        ex = robot.executed()
        if ex and ex[-1].enabled and (ex[-1].rate_r or ex[-1].rate_l):
            key = (ex[-1].rate_r, ex[-1].rate_l)
            i = len(ex) - 1
            while (i > 0 and ex[i - 1].enabled and (ex[i - 1].rate_r, ex[i - 1].rate_l) == key
                   and ex[i].t - ex[i - 1].t < max_gap):
                i -= 1
            start = max(ex[i].t, since)
            if ex[-1].t - start >= min_s:
                return start, ex[-1].t, key
        if time.monotonic() > deadline:
            lag = robot.sim.stats()['lag_max_ns'] * 1e-9
            raise AssertionError(f'no steady run of {min_s} s of executed commands in '
                                 f'{timeout_s} s (lag: {lag:.2f} s)')
        if poll:
            poll(0.1)
        else:
            time.sleep(0.1)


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
        h.cmd = cmd
        robot.sim.edges()
        t0, t1, (rate_r, rate_l) = steady(robot, 0.7, 15.0)
        edges = robot.sim.edges()
        for wheel, commanded, kinematic in ((0, rate_r, expected_rates(cmd)[0]),
                                            (1, rate_l, expected_rates(cmd)[1])):
            # from 0.3 s into the run (the ramp is over) to its last executed command
            measured = step_rate(edges, wheel, t0 + 0.3, t1)
            assert measured == pytest.approx(commanded / 1000.0, rel=0.01), (cmd, wheel)
            assert measured == pytest.approx(kinematic, rel=0.01), (cmd, wheel)
    verdict(h, robot, 'rates')


def test_the_ramp_respects_the_acceleration_limit(rig):
    h, robot, _ = rig
    info = h.node.core.robot_info
    limit = info.max_step_accel_10 * 10.0
    robot.sim.edges()
    h.cmd = (0.25, 0.0)
    steady(robot, 0.5, 15.0)
    edges = robot.sim.edges()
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
    h.cmd = (0.15, 0.0)
    steady(robot, 0.5, 15.0)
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
    steady(robot, 0.3, 15.0)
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
    # the rate on the MCU's own clock, from the time stamps of the frames the bridge accepted:
    # frames the MCU dropped or the link lost count as missing, while the host's lag behind
    # the simulation (a loaded machine) does not
    core = h.node.core
    n0, m0 = core.counters.telemetry, core.odometry._last[2]
    wait_for(lambda: False, 3.0)
    n1, m1 = core.counters.telemetry, core.odometry._last[2]
    rate = (n1 - n0) / (((m1 - m0) % (1 << 24)) * 1e-3)
    assert rate == pytest.approx(1000.0 / info.telemetry_period_ms, abs=0.7)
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


def test_step_pulse_jitter_at_the_maximum_rate(images):
    """The brief's target (< 20 us at the maximum step rate), on base_usb in a session."""
    jitter = measure_step_jitter(images[1]['base_usb'], 4000, binary=images[0])
    print('\n[jitter at 4000 steps/s] ' + ', '.join(
        f"{k}: period {v['period_s'] * 1e6:.2f} us, peak {v['peak_s'] * 1e6:.2f} us, "
        f"rms {v['rms_s'] * 1e6:.3f} us over {v['edges']} edges" for k, v in jitter.items()))
    for v in jitter.values():
        assert v['period_s'] == pytest.approx(250e-6, rel=1e-3)
        assert v['peak_s'] < 20e-6


def test_radio_topology_dongle_air_base(images, tmp_path):
    """dongle.elf <-> modelled NRF24L01 air <-> base.elf: handshake, rates within 1 %, loss
    recovered by the radios' retransmits, injected (sniffed and replayed) payloads and jamming:
    no foreign command executed, the pulses stop <= 0.3 s after the last executed command."""
    from chaos_patrol.link.hostlink import SessionRequest
    robot = FirmwareRobot(images, tmp_path, radio=True)
    sim = robot.sim
    host = SimulatedHost(sim, DEMO_LINK_KEY, SessionRequest(250, 67, 3000, 1000))
    try:
        host.run(2.5)
        assert host.host.up, sim.stderr_lines[-10:]
        host.rates = (1, 1_500_000, -800_000)
        sim.edges()
        t0, t1, key = steady(robot, 1.0, 10.0, poll=host.run)
        edges = sim.edges()
        assert key == (1_500_000, -800_000)
        assert step_rate(edges, 0, t0 + 0.3, t1) == pytest.approx(1500.0, rel=0.01)
        assert step_rate(edges, 1, t0 + 0.3, t1) == pytest.approx(-800.0, rel=0.01)
        # 20 % of the packets (and acks) lost: the radios retransmit, the robot keeps going
        sim.set_air(loss=0.2)
        host.run(0.5)
        n0 = len(robot.executed())
        t0, t1, _ = steady(robot, 0.6, 10.0, poll=host.run, max_gap=0.2)
        gaps = np.diff([ex.t for ex in robot.executed()[n0:]])
        print(f'\n[radio, 20 % loss] executed command gaps: median '
              f'{np.median(gaps) * 1e3:.0f} ms, max {gaps.max() * 1e3:.0f} ms')
        edges = sim.edges()
        st = sim.stats()
        assert st['dongle.retx'] > 10 and st['dongle.lost'] + st['base.lost'] > 10
        assert step_rate(edges, 0, t0 + 0.1, t1) == pytest.approx(1500.0, rel=0.01)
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


class HarnessWire:
    """The BridgeCore's serial link on the harness's pty, for a paused, stepped simulation."""

    def __init__(self, sim):
        import os
        import tty
        from chaos_patrol.link import protocol as p
        from chaos_patrol.link.host import LinkCounters
        self.os, self.sim = os, sim
        self.fd = os.open(sim.port, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        tty.setraw(self.fd)
        self.decoder = p.StreamDecoder(p.TO_HOST)
        self.counters = LinkCounters()
        self.connected, self.generation, self.last_error = True, 1, ''
        self.now = 0.0

    def send(self, frame):
        self.os.write(self.fd, frame)
        return True

    def drain(self):
        try:
            data = self.os.read(self.fd, 4096)
        except BlockingIOError:
            data = b''
        return [(self.now, pk) for pk in self.decoder.feed(data)]

    def close(self):
        self.os.close(self.fd)


def scripted_session(step, bridge, executed, set_yaw, dt):
    """The bridge's core (BridgeCore, the node's own logic) on a simulated clock runs SCRIPT:
    cmd_vel every 50 ms, commands at 20 Hz, heartbeats at 2 Hz, as the node's timers do.
    `step(t)` advances the robot to t. Per segment: the executed command at its end and the
    wheel rates [steps/s] from the telemetry step counters of its second half."""
    out, t, next_cmd, next_hb = [], 0.0, 0.0, 0.0
    bridge_ready = 3.0                     # the handshake (the firmware's HKDF takes 0.16 s)
    segments = [((0.0, 0.0), bridge_ready)] + list(SCRIPT)
    for k, (cmd, seconds) in enumerate(segments):
        set_yaw(cmd[1])
        frames = []
        t_end = t + seconds
        while t < t_end:
            t += dt
            step(t)
            bridge.poll()
            if t >= next_cmd:
                next_cmd += 0.05
                bridge.on_cmd_vel(*cmd)
                bridge.command_tick()
            if t >= next_hb:
                next_hb += 0.5
                bridge.heartbeat()
            last = bridge.odometry._last
            if t > t_end - seconds / 2 and last is not None and (not frames or last != frames[-1]):
                frames.append(last)
        if k == 0:
            assert bridge.link_up and bridge.robot_info is not None
            continue
        a, b = frames[0], frames[-1]
        span = ((b[2] - a[2]) % (1 << 24)) * 1e-3
        rates = tuple((((y - x + (1 << 23)) % (1 << 24)) - (1 << 23)) / span
                      for x, y in zip(a[:2], b[:2]))
        out.append((executed()[-1], rates, len(frames)))
    return out


def test_same_session_same_telemetry_and_executed_commands_as_the_emulator(images, tmp_path):
    """One scripted session of the bridge's core against the Python emulator and against the
    firmware under simavr, both on a simulated clock (so the machine's load cannot change
    it): the same executed commands (each segment's final command exactly) and the same
    telemetry (step-counter rates over the second half of each segment, within one step per
    telemetry frame), both equal to the executed rates."""
    from chaos_patrol.link.emulator import EmulatorConfig, McuCore
    from chaos_patrol.link.host import BridgeConfig, BridgeCore
    from chaos_patrol.ranging import IRArray, RangingConfig
    from chaos_patrol.robot import DiffDriveSim, RobotParams
    from test_link_capture import SimWire

    clock_t = [0.0]
    wire = SimWire(lambda: clock_t[0])
    bridge = BridgeCore(BridgeConfig(), wire, DEMO_LINK_KEY, clock=lambda: clock_t[0])
    robot_sim = DiffDriveSim(RobotParams(), np.random.default_rng(0), pose=(1.5, 1.5, 0.0))
    ir = IRArray(RangingConfig(area_width_m=3.0, area_height_m=3.0), np.random.default_rng(2))
    core = McuCore(EmulatorConfig(), robot_sim, ir, np.random.default_rng(1),
                   link_key=DEMO_LINK_KEY, boot_counter=77)

    def emu_step(t):
        clock_t[0] = t
        wire.deliver(core, t)
        for frame in core.advance(t):
            wire._put('up', frame)
    emulated = scripted_session(
        emu_step, bridge,
        lambda: [(e.flags & 1, e.rate_r_msps if e.flags & 1 else 0,
                  e.rate_l_msps if e.flags & 1 else 0) for e in core.executed],
        lambda w: None, 0.002)

    robot = FirmwareRobot(images, tmp_path)
    hw = HarnessWire(robot.sim)
    robot.sim.pause()
    t_sim0 = robot.sim.time()
    fw_bridge = BridgeCore(BridgeConfig(), hw, DEMO_LINK_KEY, clock=lambda: hw.now)

    def fw_step(t):
        hw.now = robot.sim.run_for(t + t_sim0 - robot.sim.time()) - t_sim0
    try:
        firmware = scripted_session(
            fw_step, fw_bridge,
            lambda: [(e.enabled, e.rate_r, e.rate_l) for e in robot.executed()],
            robot.sim.set_yaw_rate, 0.005)
    finally:
        hw.close()
        robot.close()
    for (cmd, _), emu, fw in zip(SCRIPT, emulated, firmware):
        print(f'\n[{cmd}] emulator {emu}\n{" " * len(str(cmd))}   firmware {fw}')
        assert emu[0] == fw[0]                                # the same executed command
        executed_rates = (fw[0][1] / 1000.0, fw[0][2] / 1000.0)
        quantum = 2.0 / (SCRIPT[0][1] / 2)                    # 1 step at each end of the span
        assert fw[1] == pytest.approx(emu[1], abs=quantum + 1.0)
        assert fw[1] == pytest.approx(executed_rates, rel=0.005, abs=quantum + 1.0)
