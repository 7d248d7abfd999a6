"""The robot's MCU side of the link, emulated: protocol, watchdog, wire timing and faults.

Two layers, both pure Python + numpy (no ROS):

* :class:`McuCore` is the firmware, driven by time stamps: the protocol-v2 endpoint
  :class:`~chaos_patrol.link.mcu.McuLink` (handshake, counters, deadlines, bounds, the
  watchdog: the same state machine as ``firmware/core/link.c``) around a
  :class:`~chaos_patrol.robot.DiffDriveSim`, with telemetry from the simulated step counters,
  gyro and IR sensors.
* :class:`PtyEmulator` attaches a core to a pseudo-terminal and plays the wire: a pty moves
  bytes instantly, so the emulator spaces them by 10 bit times at the baud rate in both
  directions itself, and injects faults (:class:`LinkFaults`): bit errors, whole-frame loss,
  latency, garbage bursts, a UART at another baud rate than the host's (bytes resampled the
  way a real UART receiver would) and the port vanishing and coming back.

Every executed command and every watchdog trip is logged with its time, so tests can prove
that no corrupted frame was ever executed and that the motors stopped in time.
"""

from __future__ import annotations

import errno
import math
import os
import pty
import select
import termios
import threading
import time
import tty
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from chaos_patrol.config import ConfigError, param
from chaos_patrol.keys import DEMO_LINK_KEY
from chaos_patrol.link import protocol as p
from chaos_patrol.link.mcu import McuLink, RobotConstants
from chaos_patrol.ranging import IRArray, sharp_output_v
from chaos_patrol.robot import DiffDriveSim

BITS_PER_BYTE = 10            # 8N1: start + 8 data + stop

_BAUD_CONSTANTS = {getattr(termios, f'B{b}'): b for b in (
    1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200, 230400, 460800, 921600)
    if hasattr(termios, f'B{b}')}


@dataclass(frozen=True)
class EmulatorConfig:
    """Firmware constants of the emulated MCU."""

    baud: int = param(9600, 'UART baud rate of the emulated MCU', low=300, high=4000000)
    sim_dt_s: float = param(0.004, 'simulation step of the emulated robot [s]',
                            low=0.0005, high=0.05)
    adc_ref_v: float = param(5.0, 'ADC reference voltage of the IR inputs [V]',
                             low=0.5, high=10.0)
    adc_noise_lsb: float = param(1.0, 'std of the IR ADC noise [LSB]', low=0.0, high=100.0)
    gyro_lsb_urads: int = param(1000, 'gyro reading resolution [micro-rad/s per LSB]',
                                low=1, high=65535)
    tx_buffer_bytes: int = param(96, 'MCU transmit buffer; telemetry that does not fit is '
                                 'dropped [bytes]', low=32, high=4096)
    fw_major: int = param(2, 'firmware major version', low=0, high=255)
    fw_minor: int = param(0, 'firmware minor version', low=0, high=255)


@dataclass(frozen=True)
class LinkFaults:
    """Faults injected on the emulated wire (both directions)."""

    bit_error_rate: float = param(0.0, 'probability that a bit on the wire flips',
                                  low=0.0, high=0.5)
    frame_loss: float = param(0.0, 'probability that a whole frame is lost',
                              low=0.0, high=1.0)
    delay_s: float = param(0.0, 'extra one-way latency in each direction [s]',
                           low=0.0, high=5.0)
    garbage_bytes_per_s: float = param(0.0, 'random bytes injected in bursts into each '
                                       'direction [bytes/s]', low=0.0, high=100000.0)
    host_baud: int = param(0, 'baud rate the host uses; 0 = read it from the pty settings',
                           low=0, high=4000000)

    def __post_init__(self):
        if not math.isfinite(self.delay_s):
            raise ConfigError(f'delay_s: expected a finite delay, got {self.delay_s!r}')


@dataclass(frozen=True)
class ExecutedCommand:
    """A command the emulated MCU executed."""

    t: float
    counter: int
    flags: int
    rate_r_msps: int
    rate_l_msps: int
    deadline_ms: int
    session: int            # number of the MCU's session (1 = the first since boot)


def wrap_i32(value: int) -> int:
    """Wrap an integer to int32 two's complement (how the MCU's counters overflow)."""
    return ((int(value) + 0x80000000) & 0xFFFFFFFF) - 0x80000000


def uart_resample(data: bytes, tx_baud: float, rx_baud: float) -> bytes:
    """Bytes a UART at ``rx_baud`` reads from back-to-back 8N1 bytes sent at ``tx_baud``.

    The receiver waits for a falling edge, samples the start bit at its middle, the 8 data
    bits (LSB first) and the stop bit at the middles of its own bit times. A low stop bit is
    a framing error, delivered as 0x00 (Linux raw mode without PARMRK). Equal rates return
    ``data`` unchanged.
    """
    if tx_baud == rx_baud or not data:
        return bytes(data)
    bit_tx = 1.0 / tx_baud
    bit_rx = 1.0 / rx_baud
    n = len(data)
    end = n * BITS_PER_BYTE * bit_tx

    def level(t: float) -> int:
        if t < 0.0 or t >= end:
            return 1
        k = int(t / bit_tx)
        byte_i, bit_i = divmod(k, BITS_PER_BYTE)
        if bit_i == 0:
            return 0
        if bit_i == 9:
            return 1
        return (data[byte_i] >> (bit_i - 1)) & 1

    # falling edges happen only at start bits or inside data bits; scan at tx bit boundaries
    edges = []
    prev = 1
    for k in range(n * BITS_PER_BYTE):
        lv = level((k + 0.5) * bit_tx)
        if prev == 1 and lv == 0:
            edges.append(k * bit_tx)
        prev = lv
    out = bytearray()
    busy_until = -1.0
    for t0 in edges:
        if t0 < busy_until:
            continue
        if level(t0 + 0.5 * bit_rx) != 0:
            continue
        value = 0
        for b in range(8):
            value |= level(t0 + (1.5 + b) * bit_rx) << b
        stop = level(t0 + 9.5 * bit_rx)
        out.append(value if stop else 0)
        busy_until = t0 + 9.5 * bit_rx
    return bytes(out)


def flip_bits(data: bytes, ber: float, rng: np.random.Generator) -> tuple[bytes, int]:
    """Flip each bit of ``data`` with probability ``ber``; return the bytes and flip count."""
    if ber <= 0.0 or not data:
        return bytes(data), 0
    arr = np.frombuffer(bytes(data), dtype=np.uint8).copy()
    flips = rng.random((arr.size, 8)) < ber
    if not flips.any():
        return bytes(data), 0
    masks = (flips * (1 << np.arange(8))).sum(axis=1).astype(np.uint8)
    return (arr ^ masks).tobytes(), int(flips.sum())


class McuCore:
    """The MCU firmware around a simulated robot (time-driven, no I/O).

    The protocol is :class:`~chaos_patrol.link.mcu.McuLink` (the same state machine as
    ``firmware/core/link.c``); this class adds what the board does: it runs the simulated
    robot, applies the motor targets, feeds the watchdog check at every simulation step, and
    samples the step counters, gyro and IR sensors (ray cast with
    :class:`~chaos_patrol.ranging.IRArray`, converted to ADC counts through the Sharp curve)
    for telemetry.

    Parameters
    ----------
    config
        Firmware constants.
    sim
        The simulated robot; its params give the constants and hard limits.
    ir
        IR sensor model, or None (the IR readings are then 0 and IR_ERROR is set).
    rng
        Random generator for the ADC noise.
    link_key
        The link key provisioned in the MCU (None: an unprovisioned EEPROM).
    boot_counter
        The EEPROM boot counter of this boot (None: a random one, as after provisioning).
    """

    def __init__(self, config: EmulatorConfig, sim: DiffDriveSim, ir: IRArray | None = None,
                 rng: np.random.Generator | None = None, link_key: bytes | None = DEMO_LINK_KEY,
                 boot_counter: int | None = None) -> None:
        self.config = config
        self.sim = sim
        self.ir = ir
        self.rng = rng if rng is not None else np.random.default_rng(1)
        prm = sim.params
        self.robot = RobotConstants(
            steps_per_rev=min(prm.steps_per_rev, 0xFFFF), microsteps=min(prm.microsteps, 255),
            wheel_radius_10um=min(round(prm.wheel_radius_m * 1e5), 0xFFFF),
            half_track_10um=min(round(prm.half_track_m * 1e5), 0xFFFF),
            gyro_lsb_urads=config.gyro_lsb_urads,
            max_step_rate=min(math.ceil(prm.wheel_rate_max_rps * prm.steps_per_rad), 0xFFFF),
            max_step_accel_10=min(math.ceil(prm.wheel_accel_max_rps2 * prm.steps_per_rad / 10),
                                  0xFFFF),
            fw_major=config.fw_major, fw_minor=config.fw_minor)
        if boot_counter is None:
            boot_counter = int.from_bytes(os.urandom(4), 'little')
        self.link = McuLink(link_key, boot_counter, self.robot)
        self.link.on_execute = self._on_execute
        self.lock = threading.RLock()
        self.t0: float | None = None
        self.executed: deque[ExecutedCommand] = deque(maxlen=100000)
        self.watchdog_trips: list[tuple[float, float]] = []   # (last executed command, trip)
        self._last_exec_t: float | None = None
        self._exec_t = 0.0                  # receive time of the bytes being handled
        self._gyro_sum = 0.0
        self._gyro_n = 0

    # ------------------------------------------------------------------ state
    @property
    def enabled(self) -> bool:
        """Motor drivers enabled."""
        return self.link.enabled

    @property
    def rate_msps(self) -> tuple[int, int]:
        """Commanded step rates [milli-steps/s]."""
        return self.link.rate_msps

    @property
    def hellos(self) -> int:
        """HELLOs that verified (the host tried to start a session)."""
        return self.link.counters.hellos

    @property
    def max_step_rate(self) -> int:
        """The hard step-rate limit [steps/s]."""
        return self.robot.max_step_rate

    def status(self) -> int:
        """The telemetry status byte."""
        return self.link.status(int(p.Status.IR_ERROR) if self.ir is None else 0)

    @property
    def rx_ok(self) -> int:
        """Authenticated frames received in the current session."""
        return self.link.counters.rx_ok

    @property
    def rx_bad(self) -> int:
        """Frames dropped: framing, MIC, replay."""
        c = self.link.counters
        return c.malformed + c.rx_auth + c.rx_replay

    def _time(self, now: float) -> float:
        if self.t0 is None:
            self.t0 = now - self.sim.t
        return now - self.t0

    @staticmethod
    def _ms(t: float) -> int:
        return int(t * 1000.0) & 0xFFFFFFFF

    def _on_execute(self, msg: p.Command, counter: int, now_ms: int) -> None:
        self._last_exec_t = self._exec_t
        self.executed.append(ExecutedCommand(self._exec_t, counter, msg.flags, msg.rate_r_msps,
                                             msg.rate_l_msps, msg.deadline_ms,
                                             self.link.counters.sessions))

    def _apply_rates(self) -> None:
        spr = self.sim.params.steps_per_rad
        r = self.link.rate_msps
        self.sim.set_wheel_rates(r[0] * 1e-3 / spr, r[1] * 1e-3 / spr)

    # ------------------------------------------------------------------ input
    def receive(self, data: bytes, now: float) -> list[bytes]:
        """Consume bytes from the host at time ``now`` [s]; return the reply frames."""
        with self.lock:
            t = self._time(now)
            self._exec_t = t
            self.link.add_entropy(time.perf_counter_ns() & 0xFFFF)
            out = self.link.receive(data, self._ms(t))
            self._apply_rates()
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
            if self.link.telemetry_due(self._ms(t)):
                out += self.telemetry(t)
            return out

    def _check_watchdog(self, t: float, out: list[bytes]) -> None:
        was = self.link.watchdog_tripped
        out += self.link.poll(self._ms(t))
        if self.link.watchdog_tripped and not was:
            self._apply_rates()
            self.watchdog_trips.append((self._last_exec_t, t))

    def ir_adc(self) -> tuple[int, ...]:
        """IR readings as 10-bit ADC counts from the ray-cast distances and the Sharp curve."""
        if self.ir is None:
            return (0,) * p.N_IR
        cfg = self.ir.config
        d = self.ir.true_distances(self.sim.pose) + cfg.noise_m * self.rng.normal(size=p.N_IR)
        # the sensor's whole curve: closer than its peak the output falls again, so an object
        # at 3 cm reads like one at 25 cm (the host's guard latches that; guard.py)
        volts = sharp_output_v(np.maximum(d, 0.0))
        full = (1 << p.IR_BITS) - 1
        counts = volts / self.config.adc_ref_v * full + \
            self.config.adc_noise_lsb * self.rng.normal(size=p.N_IR)
        return tuple(int(c) for c in np.clip(np.round(counts), 0, full))

    def telemetry(self, t: float) -> list[bytes]:
        """Sample the robot and seal a telemetry frame for MCU time ``t`` [s]."""
        steps = self.sim.step_counts
        gyro = self._gyro_sum / self._gyro_n if self._gyro_n else self.sim.gyro_rate()
        self._gyro_sum, self._gyro_n = 0.0, 0
        raw = round(gyro * 1e6 / self.config.gyro_lsb_urads)
        board = int(p.Status.IR_ERROR) if self.ir is None else 0
        return self.link.telemetry(self._ms(t), int(steps[0]), int(steps[1]), raw, board,
                                   self.ir_adc())


@dataclass
class WireStats:
    """Counters of the emulated wire."""

    bytes_to_host: int = 0
    bytes_from_host: int = 0
    frames_to_host: int = 0
    frames_lost_to_host: int = 0
    frames_lost_from_host: int = 0
    tx_overflow_frames: int = 0
    bits_flipped: int = 0
    garbage_bytes: int = 0
    port_opens: int = 0


class PtyEmulator:
    """Run a :class:`McuCore` behind a pseudo-terminal at the real baud rate.

    Parameters
    ----------
    core
        The firmware logic.
    faults
        Initial wire faults (change them at runtime with :meth:`set_faults`).
    link_path
        If given, a symlink kept pointing at the current pty (like a udev
        ``/dev/serial/by-id`` link); it disappears while the port is closed.
    seed
        Seed of the fault random generator.
    """

    def __init__(self, core: McuCore, faults: LinkFaults | None = None,
                 link_path: str | os.PathLike | None = None, seed: int = 2) -> None:
        self.core = core
        self.faults = faults or LinkFaults()
        self.link_path = Path(link_path) if link_path is not None else None
        self.rng = np.random.default_rng(seed)
        self.stats = WireStats()
        self.master: int | None = None
        self.slave: int | None = None
        self.device: str | None = None
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._rx_split = bytearray()
        self._rx_clock = 0.0
        self._rx_line: deque[tuple[float, bytes]] = deque()
        self._tx_queue: deque[bytes] = deque()
        self._tx_queued = 0
        self._tx_clock = 0.0
        self._tx_current = b''
        self._tx_line: deque[tuple[float, bytes]] = deque()
        self._last = time.monotonic()
        self.error: BaseException | None = None

    # ------------------------------------------------------------------ port
    def open_port(self) -> str:
        """Create a new pty (and point the symlink at it); return the device path."""
        with self._lock:
            if self.master is not None:
                return self.device
            master, slave = pty.openpty()
            tty.setraw(slave)
            attrs = termios.tcgetattr(slave)
            speed = _speed_constant(self.core.config.baud)
            if speed is not None:
                attrs[4] = attrs[5] = speed
            termios.tcsetattr(slave, termios.TCSANOW, attrs)
            os.set_blocking(master, False)
            self.master, self.slave = master, slave
            self.device = os.ttyname(slave)
            if self.link_path is not None:
                tmp = self.link_path.with_name(self.link_path.name + '.tmp')
                if tmp.is_symlink() or tmp.exists():
                    tmp.unlink()
                tmp.symlink_to(self.device)
                os.replace(tmp, self.link_path)
            self._rx_split.clear()
            self._rx_line.clear()
            self._tx_line.clear()
            self._tx_queue.clear()
            self._tx_queued = 0
            self._tx_current = b''
            self.stats.port_opens += 1
            return self.device

    def close_port(self) -> None:
        """Make the port vanish (cable pulled): close the pty and remove the symlink."""
        with self._lock:
            if self.link_path is not None and self.link_path.is_symlink():
                self.link_path.unlink()
            for fd in (self.master, self.slave):
                if fd is not None:
                    try:
                        os.close(fd)
                    except OSError:
                        pass
            self.master = self.slave = None
            self.device = None
            # what sat in the UART buffers goes nowhere
            self._tx_queue.clear()
            self._tx_queued = 0
            self._tx_current = b''
            self._rx_split.clear()

    @property
    def is_open(self) -> bool:
        """True while the pty exists."""
        return self.master is not None

    def set_faults(self, faults: LinkFaults) -> None:
        """Change the injected faults."""
        with self._lock:
            self.faults = faults

    def host_baud(self) -> int:
        """Baud rate the host side uses (from the fault setting or the pty's termios)."""
        if self.faults.host_baud:
            return self.faults.host_baud
        with self._lock:
            if self.master is None:
                return self.core.config.baud
            try:
                speed = termios.tcgetattr(self.master)[5]
            except termios.error:
                return self.core.config.baud
        return _BAUD_CONSTANTS.get(speed, self.core.config.baud)

    # ------------------------------------------------------------------ thread
    def start(self) -> 'PtyEmulator':
        """Open the port and start the emulator thread."""
        self.open_port()
        self._stop.clear()
        self._last = time.monotonic()
        self._thread = threading.Thread(target=self._run, name='robot-emulator', daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the thread and close the port."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.close_port()

    def __enter__(self) -> 'PtyEmulator':
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                self.tick(time.monotonic())
                master = self.master
                if master is None:
                    time.sleep(0.001)
                    continue
                try:
                    select.select([master], [], [], 0.001)
                except (OSError, ValueError):
                    time.sleep(0.001)
        except BaseException as exc:          # surfaced to the tests, never silent
            self.error = exc
            raise

    def tick(self, now: float) -> None:
        """Do one round of wire I/O and firmware work at time ``now`` [s]."""
        with self._lock:
            faults = self.faults
            dt = max(0.0, now - self._last)
            self._last = now
            if self.master is not None:
                self._read_host(now, faults)
            self._inject_garbage(dt, faults)
            self._deliver_to_core(now)
            for frame in self.core.advance(now):
                self._queue_to_host(frame, faults)
            if self.master is not None:
                self._serialise_to_host(now, faults)
                self._write_host(now)

    # downlink: host -> MCU
    def _read_host(self, now: float, faults: LinkFaults) -> None:
        try:
            data = os.read(self.master, 4096)
        except BlockingIOError:
            return
        except OSError as exc:
            if exc.errno in (errno.EIO, errno.EBADF):
                return
            raise
        if not data:
            return
        self.stats.bytes_from_host += len(data)
        host_baud = self.host_baud()
        self._rx_clock = max(self._rx_clock, now)
        units = []
        self._rx_split += data
        while True:
            i = self._rx_split.find(0)
            if i < 0:
                break
            units.append(bytes(self._rx_split[:i + 1]))
            del self._rx_split[:i + 1]
        if len(self._rx_split) > 64:
            units.append(bytes(self._rx_split))
            self._rx_split.clear()
        for unit in units:
            self._rx_clock += len(unit) * BITS_PER_BYTE / host_baud
            if faults.frame_loss and self.rng.random() < faults.frame_loss:
                self.stats.frames_lost_from_host += 1
                continue
            unit = uart_resample(unit, host_baud, self.core.config.baud)
            unit, n = flip_bits(unit, faults.bit_error_rate, self.rng)
            self.stats.bits_flipped += n
            self._rx_line.append((self._rx_clock + faults.delay_s, unit))

    def _inject_garbage(self, dt: float, faults: LinkFaults) -> None:
        rate = faults.garbage_bytes_per_s
        if rate <= 0.0 or dt <= 0.0 or self._tx_queued > 4 * self.core.config.tx_buffer_bytes:
            return
        # bursts of 1..40 bytes, as many as the rate asks for on average
        bursts = self.rng.poisson(rate * dt / 20.5)
        for _ in range(int(bursts)):
            n = int(self.rng.integers(1, 41))
            junk = self.rng.integers(0, 256, n, dtype=np.uint8).tobytes()
            self.stats.garbage_bytes += 2 * n
            t = self._last + faults.delay_s
            self._rx_line.append((t, junk))
            self._tx_queue.append(self.rng.integers(0, 256, n, dtype=np.uint8).tobytes())
            self._tx_queued += n

    def _deliver_to_core(self, now: float) -> None:
        while self._rx_line and self._rx_line[0][0] <= now:
            t, unit = self._rx_line.popleft()
            for frame in self.core.receive(unit, t):
                self._queue_to_host(frame, self.faults)

    # uplink: MCU -> host
    def _queue_to_host(self, frame: bytes, faults: LinkFaults) -> None:
        if self.master is None:
            return                   # the UART still sends, but into a pulled cable
        if faults.frame_loss and self.rng.random() < faults.frame_loss:
            self.stats.frames_lost_to_host += 1
            return
        limit = self.core.config.tx_buffer_bytes
        if self._tx_queued + len(frame) > limit and not _is_telemetry(frame):
            # replies and fault reports go first: make room by dropping queued telemetry
            kept = deque()
            for queued in self._tx_queue:
                if self._tx_queued + len(frame) > limit and _is_telemetry(queued):
                    self._tx_queued -= len(queued)
                    self.stats.tx_overflow_frames += 1
                else:
                    kept.append(queued)
            self._tx_queue = kept
        if self._tx_queued + len(frame) > limit:
            self.stats.tx_overflow_frames += 1
            return
        self._tx_queue.append(frame)
        self._tx_queued += len(frame)
        self.stats.frames_to_host += 1

    def _serialise_to_host(self, now: float, faults: LinkFaults) -> None:
        byte_time = BITS_PER_BYTE / self.core.config.baud
        if not self._tx_queue and not self._tx_current:
            self._tx_clock = max(self._tx_clock, now)
            return
        self._tx_clock = max(self._tx_clock, now - byte_time)
        sent = bytearray()
        while self._tx_clock + byte_time <= now:
            if not self._tx_current:
                if not self._tx_queue:
                    break
                self._tx_current = self._tx_queue.popleft()
                self._tx_queued -= len(self._tx_current)
            sent.append(self._tx_current[0])
            self._tx_current = self._tx_current[1:]
            self._tx_clock += byte_time
        if not sent:
            return
        chunk = uart_resample(bytes(sent), self.core.config.baud, self.host_baud())
        chunk, n = flip_bits(chunk, faults.bit_error_rate, self.rng)
        self.stats.bits_flipped += n
        self._tx_line.append((self._tx_clock + faults.delay_s, chunk))

    def _write_host(self, now: float) -> None:
        while self._tx_line and self._tx_line[0][0] <= now:
            _, chunk = self._tx_line.popleft()
            try:
                os.write(self.master, chunk)
                self.stats.bytes_to_host += len(chunk)
            except BlockingIOError:
                pass                 # nobody reads the port: the bytes are lost, as on a UART
            except OSError as exc:
                if exc.errno not in (errno.EIO, errno.EBADF):
                    raise


def _is_telemetry(frame: bytes) -> bool:
    """True for a telemetry frame (its type byte is in clear)."""
    try:
        return p.decode_block(frame.rstrip(b'\x00')).msg_type == p.MsgType.TELEMETRY
    except p.ProtocolError:
        return False


def _speed_constant(baud: int) -> int | None:
    for const, value in _BAUD_CONSTANTS.items():
        if value == baud:
            return const
    return None


def make_emulator(robot_params=None, ranging_config=None, config: EmulatorConfig | None = None,
                  faults: LinkFaults | None = None, link_path=None, seed: int = 0,
                  pose=(1.0, 1.0, 0.0), link_key: bytes | None = DEMO_LINK_KEY,
                  boot_counter: int | None = None) -> PtyEmulator:
    """Build a (not yet started) :class:`PtyEmulator` around a fresh simulated robot.

    ``link_key`` is the key provisioned in the emulated MCU (None: unprovisioned);
    ``boot_counter`` its EEPROM boot counter (None: random, as a fresh provisioning sets it).
    """
    from chaos_patrol.ranging import RangingConfig
    from chaos_patrol.robot import RobotParams

    rng = np.random.default_rng(seed)
    seeds = rng.integers(1 << 31, size=4)
    sim = DiffDriveSim(robot_params or RobotParams(), np.random.default_rng(seeds[0]), pose=pose)
    ir = IRArray(ranging_config or RangingConfig(), np.random.default_rng(seeds[1]))
    core = McuCore(config or EmulatorConfig(), sim, ir, np.random.default_rng(seeds[2]),
                   link_key=link_key, boot_counter=boot_counter)
    return PtyEmulator(core, faults, link_path, seed=int(seeds[3]))


__all__ = ['EmulatorConfig', 'LinkFaults', 'McuCore', 'PtyEmulator', 'ExecutedCommand',
           'WireStats', 'make_emulator', 'uart_resample', 'flip_bits', 'wrap_i32']
