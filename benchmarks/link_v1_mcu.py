"""Protocol version 1's MCU emulator core, kept only for benchmarks/bench_link.py (v1 vs v2).

The firmware logic of version 1 (CRC, 8-bit sequence numbers, HELLO without keys) as it was
before version 2 replaced it; it plugs into :class:`chaos_patrol.link.emulator.PtyEmulator`
like the v2 core. Never used by the bridge: version 1 is insecure (docs/protocol.md).
"""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass

import numpy as np

import link_v1 as p
from chaos_patrol.config import param
from chaos_patrol.ranging import IRArray, sharp_voltage
from chaos_patrol.robot import DiffDriveSim


@dataclass(frozen=True)
class EmulatorConfigV1:
    """Firmware constants of the emulated MCU."""

    baud: int = param(9600, 'UART baud rate of the emulated MCU', low=300, high=4000000)
    watchdog_s: float = param(0.25, 'stop the motors when no valid command arrived for this '
                              'long (until a HELLO sets another value) [s]', low=0.02, high=5.0)
    telemetry_rate_hz: float = param(15.0, 'telemetry rate until a HELLO sets another [Hz]',
                                     low=1.0, high=50.0)
    sim_dt_s: float = param(0.004, 'simulation step of the emulated robot [s]',
                            low=0.0005, high=0.05)
    adc_ref_v: float = param(5.0, 'ADC reference voltage of the IR inputs [V]',
                             low=0.5, high=10.0)
    adc_noise_lsb: float = param(1.0, 'std of the IR ADC noise [LSB]', low=0.0, high=100.0)
    gyro_lsb_urads: int = param(1000, 'gyro reading resolution [micro-rad/s per LSB]',
                                low=1, high=65535)
    tx_buffer_bytes: int = param(96, 'MCU transmit buffer; telemetry that does not fit is '
                                 'dropped [bytes]', low=32, high=4096)
    fw_major: int = param(1, 'firmware major version', low=0, high=255)
    fw_minor: int = param(0, 'firmware minor version', low=0, high=255)


@dataclass(frozen=True)
class ExecutedCommand:
    """A command the emulated MCU executed."""

    t: float
    seq: int
    flags: int
    rate_r_msps: int
    rate_l_msps: int


def wrap_i32(value: int) -> int:
    """Wrap an integer to int32 two's complement (how the MCU's counters overflow)."""
    return ((int(value) + 0x80000000) & 0xFFFFFFFF) - 0x80000000


class McuCoreV1:
    """The MCU firmware logic around a simulated robot (time-driven, no I/O).

    Parameters
    ----------
    config
        Firmware constants.
    sim
        The simulated robot; its params give the constants reported in ROBOT_INFO.
    ir
        IR sensor model, or None (the IR readings are then 0 and IR_ERROR is set).
    rng
        Random generator for the ADC noise.
    """

    def __init__(self, config: EmulatorConfigV1, sim: DiffDriveSim, ir: IRArray | None = None,
                 rng: np.random.Generator | None = None) -> None:
        self.config = config
        self.sim = sim
        self.ir = ir
        self.rng = rng if rng is not None else np.random.default_rng(1)
        self.decoder = p.StreamDecoder()
        self.lock = threading.RLock()
        self.t0: float | None = None
        self.watchdog_s = config.watchdog_s
        self.telemetry_period_s = 1.0 / config.telemetry_rate_hz
        self.tx_seq = 0
        self.last_cmd_seq = 0
        self.have_cmd = False
        self.enabled = False
        self.rate_msps = (0, 0)
        self.rate_limited = False
        self.configured = False
        self.watchdog_tripped = False
        self.last_cmd_time: float | None = None
        self.faults_active = 0
        self.fault_counts: dict[int, int] = {}
        self.stale_commands = 0
        self.executed: deque[ExecutedCommand] = deque(maxlen=100000)
        self.watchdog_trips: list[tuple[float, float]] = []   # (last valid command, trip)
        self.hellos = 0
        self._next_telemetry: float | None = None
        self._gyro_sum = 0.0
        self._gyro_n = 0
        prm = sim.params
        self.max_step_rate = min(int(prm.wheel_rate_max_rps * prm.steps_per_rad), 0xFFFF)

    # ------------------------------------------------------------------ helpers
    def _time(self, now: float) -> float:
        if self.t0 is None:
            self.t0 = now - self.sim.t
        return now - self.t0

    def _frame(self, msg: p.Message) -> bytes:
        frame = p.encode(msg, self.tx_seq)
        self.tx_seq = (self.tx_seq + 1) & 0xFF
        return frame

    def _raise_fault(self, code: p.FaultCode, detail: int = 0) -> bytes:
        self.faults_active |= 1 << (int(code) - 1)
        count = self.fault_counts.get(int(code), 0) + 1
        self.fault_counts[int(code)] = count
        detail = max(-0x8000, min(0x7FFF, int(detail)))
        return self._frame(p.FaultReport(int(code), self.faults_active & 0xFFFF,
                                         min(count, 0xFFFF), detail))

    def _apply_rates(self) -> None:
        spr = self.sim.params.steps_per_rad
        self.sim.set_wheel_rates(self.rate_msps[0] * 1e-3 / spr, self.rate_msps[1] * 1e-3 / spr)

    def status(self) -> int:
        """Return the telemetry status byte."""
        s = 0
        s |= p.Status.ENABLED if self.enabled else 0
        s |= p.Status.WATCHDOG if self.watchdog_tripped else 0
        s |= p.Status.FAULT if self.faults_active else 0
        s |= p.Status.RATE_LIMITED if self.rate_limited else 0
        s |= p.Status.CONFIGURED if self.configured else 0
        s |= p.Status.IR_ERROR if self.ir is None else 0
        return int(s)

    @property
    def rx_ok(self) -> int:
        """Valid frames received."""
        return self.decoder.stats.frames_ok

    @property
    def rx_bad(self) -> int:
        """Frames dropped by the decoder (CRC, malformed, version, overlong)."""
        return self.decoder.stats.frames_bad

    # ------------------------------------------------------------------ input
    def receive(self, data: bytes, now: float) -> list[bytes]:
        """Consume bytes from the host at time ``now`` [s]; return the reply frames."""
        with self.lock:
            t = self._time(now)
            replies = []
            for frame in self.decoder.feed(data):
                replies.extend(self._handle(frame, t))
            return replies

    def _handle(self, frame: p.Frame, t: float) -> list[bytes]:
        msg = frame.msg
        if isinstance(msg, p.Command):
            return self._command(frame.seq, msg, t)
        if isinstance(msg, p.Hello):
            return [self._hello(msg)]
        if isinstance(msg, p.Heartbeat):
            return [self._frame(p.HeartbeatAck(msg.host_time_ms, int(t * 1000) & 0xFFFFFFFF,
                                               self.rx_ok & 0xFFFF, self.rx_bad & 0xFFFF))]
        return []    # MCU -> host messages sent to the MCU are ignored

    def _hello(self, msg: p.Hello) -> bytes:
        self.hellos += 1
        self.watchdog_s = min(max(msg.watchdog_ms, 20), 5000) / 1000.0
        period_ms = min(max(msg.telemetry_period_ms, 20), 1000)
        self.telemetry_period_s = period_ms / 1000.0
        self.have_cmd = False
        self.enabled = False
        self.rate_msps = (0, 0)
        self._apply_rates()
        self.configured = True
        prm = self.sim.params
        return self._frame(p.RobotInfo(
            nonce=msg.nonce, fw_major=self.config.fw_major, fw_minor=self.config.fw_minor,
            steps_per_rev=min(prm.steps_per_rev, 0xFFFF), microsteps=min(prm.microsteps, 255),
            n_ir=p.N_IR, adc_bits=p.IR_BITS,
            wheel_radius_10um=min(round(prm.wheel_radius_m * 1e5), 0xFFFF),
            half_track_10um=min(round(prm.half_track_m * 1e5), 0xFFFF),
            max_step_rate=self.max_step_rate,
            max_step_accel_10=min(round(prm.wheel_accel_max_rps2 * prm.steps_per_rad / 10),
                                  0xFFFF),
            gyro_lsb_urads=self.config.gyro_lsb_urads,
            watchdog_ms=round(self.watchdog_s * 1000), telemetry_period_ms=period_ms))

    def _command(self, seq: int, msg: p.Command, t: float) -> list[bytes]:
        if self.have_cmd and not p.seq_newer(seq, self.last_cmd_seq):
            self.stale_commands += 1
            return []
        out = []
        self.have_cmd = True
        self.last_cmd_seq = seq
        self.last_cmd_time = t
        self.watchdog_tripped = False
        limit = self.max_step_rate * 1000
        rr, rl = msg.rate_r_msps, msg.rate_l_msps
        clipped = (max(-limit, min(limit, rr)), max(-limit, min(limit, rl)))
        self.rate_limited = clipped != (rr, rl)
        if self.rate_limited and not self.faults_active & (1 << (p.FaultCode.BAD_COMMAND - 1)):
            out.append(self._raise_fault(p.FaultCode.BAD_COMMAND, max(abs(rr), abs(rl)) // 1000))
        if msg.flags & p.CommandFlags.CLEAR_FAULTS:
            self.faults_active = 0
        self.enabled = bool(msg.flags & p.CommandFlags.ENABLE)
        self.rate_msps = clipped if self.enabled else (0, 0)
        self._apply_rates()
        self.executed.append(ExecutedCommand(t, seq, msg.flags, rr, rl))
        return out

    # ------------------------------------------------------------------ time
    def advance(self, now: float) -> list[bytes]:
        """Run the robot and the firmware up to ``now`` [s]; return frames to send."""
        with self.lock:
            t = self._time(now)
            out = []
            dt = self.config.sim_dt_s
            if t - self.sim.t > 0.5:          # the host stalled us: do not replay the gap
                self.sim.t = t - 0.5
            while self.sim.t + dt <= t + 1e-9:
                self._check_watchdog(self.sim.t + dt, out)
                self.sim.step(dt)
                self._gyro_sum += self.sim.gyro_rate()
                self._gyro_n += 1
            self._check_watchdog(t, out)
            if self._next_telemetry is None or self._next_telemetry > t + 1.0:
                self._next_telemetry = t + self.telemetry_period_s
            if t >= self._next_telemetry:
                out.append(self._frame(self.telemetry(t)))
                self._next_telemetry += self.telemetry_period_s
                if self._next_telemetry < t:
                    self._next_telemetry = t + self.telemetry_period_s
            return out

    def _check_watchdog(self, t: float, out: list[bytes]) -> None:
        if (self.last_cmd_time is None or self.watchdog_tripped
                or t - self.last_cmd_time <= self.watchdog_s):
            return
        self.watchdog_tripped = True
        self.enabled = False
        self.rate_msps = (0, 0)
        self._apply_rates()
        self.watchdog_trips.append((self.last_cmd_time, t))
        late_ms = round((t - self.last_cmd_time) * 1000)
        out.append(self._raise_fault(p.FaultCode.WATCHDOG, late_ms))

    def ir_adc(self) -> tuple[int, ...]:
        """IR readings as 10-bit ADC counts from the ray-cast distances and the Sharp curve."""
        if self.ir is None:
            return (0,) * p.N_IR
        cfg = self.ir.config
        d = self.ir.true_distances(self.sim.pose) + cfg.noise_m * self.rng.normal(size=p.N_IR)
        d = np.maximum(d, 0.9 * cfg.min_range_m)     # the curve folds back below; saturate
        volts = sharp_voltage(d)
        full = (1 << p.IR_BITS) - 1
        counts = volts / self.config.adc_ref_v * full + \
            self.config.adc_noise_lsb * self.rng.normal(size=p.N_IR)
        return tuple(int(c) for c in np.clip(np.round(counts), 0, full))

    def telemetry(self, t: float) -> p.Telemetry:
        """Build a telemetry message for MCU time ``t`` [s]."""
        steps = self.sim.step_counts
        gyro = self._gyro_sum / self._gyro_n if self._gyro_n else self.sim.gyro_rate()
        self._gyro_sum, self._gyro_n = 0.0, 0
        raw = round(gyro * 1e6 / self.config.gyro_lsb_urads)
        return p.Telemetry(
            mcu_time_ms=int(t * 1000) & 0xFFFF, steps_r=wrap_i32(steps[0]),
            steps_l=wrap_i32(steps[1]), gyro_raw=max(-0x8000, min(0x7FFF, raw)),
            status=self.status(), last_cmd_seq=self.last_cmd_seq, ir_adc=self.ir_adc())
