"""The laptop side of the link: serial I/O thread, session logic and unit conversions.

Everything :mod:`chaos_patrol.nodes.serial_bridge_node` needs that is not a ROS message lives
here, so it can be tested without ROS:

* :class:`SerialLink` owns the serial port in a background thread: it opens (and re-opens)
  the port, reads and decodes frames, writes queued frames, and never lets an I/O error out.
  Callers only enqueue and drain, so nothing they do can block on the port.
* :class:`BridgeCore` is the session around :class:`~chaos_patrol.link.hostlink.HostLink`
  (protocol version 2: handshake, counters, AEAD, command deadlines): link up/down from the
  arrival of authenticated frames, the checks of what the MCU reports (session values, robot
  constants, plausible telemetry), round-trip time from heartbeats, rejection of non-finite
  or absurd velocity commands, and "motors stay disabled after a reconnect until a fresh
  command arrives".
* :class:`StepRateConverter` (twist -> wheel step rates with rate and acceleration limits),
  :class:`StepOdometry` (step counters + gyro -> pose and twist) and
  :class:`SharpCalibration` (ADC counts -> metres) are the conversions.
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np
import serial

from chaos_patrol.config import ConfigError, param
from chaos_patrol.guard import GuardConfig, SafetyGuard
from chaos_patrol.link import protocol as p
from chaos_patrol.link.hostlink import HostLink, SessionRequest
from chaos_patrol.ranging import SENSOR_XY, SENSOR_YAWS, sharp_voltage

_DEFAULT_CAL_DISTANCES = (0.10, 0.12, 0.15, 0.20, 0.25, 0.30, 0.40, 0.50, 0.60, 0.70, 0.80)
_DEFAULT_CAL_VOLTAGES = tuple(round(float(sharp_voltage(d)), 4) for d in _DEFAULT_CAL_DISTANCES)


@dataclass(frozen=True)
class DriveConfig:
    """Wheel geometry and stepper constants used to turn twists into step rates."""

    wheel_radius_m: float = param(0.033, 'wheel radius r [m]', low=0.005, high=1.0)
    half_track_m: float = param(0.09, 'half the wheel separation l [m]', low=0.01, high=2.0)
    steps_per_rev: int = param(200, 'full steps per motor revolution (1.8 deg/step)',
                               low=1, high=100000)
    microsteps: int = param(8, 'microsteps per full step set on the drivers', low=1, high=256)
    wheel_rate_max_rps: float = param(12.0, 'largest commanded wheel rate [rad/s]',
                                      low=0.1, high=1000.0)
    wheel_accel_max_rps2: float = param(40.0, 'largest commanded wheel acceleration '
                                        '[rad/s^2]', low=0.1, high=10000.0)

    @property
    def steps_per_rad(self) -> float:
        """Step pulses (microsteps included) per radian of wheel rotation."""
        return self.steps_per_rev * self.microsteps / (2.0 * math.pi)


@dataclass(frozen=True)
class BridgeConfig:
    """Parameters of serial_bridge_node."""

    port: str = param('/dev/ttyUSB0', 'serial device (prefer /dev/serial/by-id/...)',
                      read_only=True)
    baud: int = param(9600, 'baud rate (8N1)', low=300, high=4000000, read_only=True)
    link_key_file: str = param('', 'file with the robot\'s 256-bit link key (chaos_patrol_keygen '
                               '--link); empty = the PUBLIC demo link key', read_only=True)
    allow_demo_keys: bool = param(True, 'accept an empty link_key_file (the PUBLIC demo link '
                                  'key); config/robot.yaml sets false', read_only=True)
    command_rate_hz: float = param(20.0, 'rate of wheel commands to the MCU [Hz]',
                                   low=1.0, high=50.0, read_only=True)
    telemetry_rate_hz: float = param(15.0, 'telemetry rate requested from the MCU [Hz]',
                                     low=1.0, high=50.0, read_only=True)
    heartbeat_rate_hz: float = param(2.0, 'heartbeat rate (round-trip time) [Hz]',
                                     low=0.1, high=10.0, read_only=True)
    watchdog_s: float = param(0.25, 'MCU stops the motors when no valid command arrived for '
                              'this long (sent in SESSION_CONFIG) [s]', low=0.05, high=0.3,
                              read_only=True)
    link_timeout_s: float = param(0.4, 'link is down when no authenticated frame arrived for '
                                  'this long [s]', low=0.05, high=5.0)
    reconnect_period_s: float = param(0.5, 'retry period for opening the port [s]',
                                      low=0.05, high=10.0, read_only=True)
    hello_retry_s: float = param(0.5, 'handshake retry period until the MCU answers [s]',
                                 low=0.05, high=10.0)
    cmd_timeout_s: float = param(0.3, 'velocity commands older than this stop the wheels [s]',
                                 low=0.01, high=10.0)
    reject_linear_mps: float = param(5.0, 'commands with |v| above this are rejected '
                                     '(zero) and counted [m/s]', low=0.01, high=100.0)
    reject_angular_rps: float = param(20.0, 'commands with |w| above this are rejected '
                                      '(zero) and counted [rad/s]', low=0.01, high=1000.0)
    use_stamped_cmd_vel: bool = param(True, 'cmd_vel is TwistStamped (true) or Twist (false)',
                                      read_only=True)
    initial_x_m: float = param(1.0, 'odometry x at start-up [m]', low=-1000.0, high=1000.0,
                               read_only=True)
    initial_y_m: float = param(1.0, 'odometry y at start-up [m]', low=-1000.0, high=1000.0,
                               read_only=True)
    initial_yaw_rad: float = param(0.0, 'odometry heading at start-up [rad]', low=-math.pi,
                                   high=math.pi, read_only=True)
    publish_tf: bool = param(True, 'broadcast odom -> base_link on /tf (when tf2_ros is '
                             'installed)', read_only=True)
    odom_frame_id: str = param('odom', 'frame of the odometry', read_only=True)
    base_frame_id: str = param('base_link', 'frame of the robot body', read_only=True)
    gyro_weight: float = param(0.8, 'weight of the gyro in the fused yaw rate (0 = wheels '
                               'only, 1 = gyro only)', low=0.0, high=1.0)
    gyro_bias_gain: float = param(0.05, 'gain of the gyro bias estimate while the wheels '
                                  'stand still', low=0.0, high=1.0)
    odom_position_var_m2: float = param(1e-4, 'odometry position variance [m^2]',
                                        low=0.0, high=1e3)
    odom_heading_var_rad2: float = param(1e-3, 'odometry heading variance [rad^2]',
                                         low=0.0, high=1e3)
    odom_speed_var: float = param(1e-4, 'odometry speed variance [(m/s)^2]', low=0.0,
                                  high=1e3)
    gyro_var_rps2: float = param(2.5e-5, 'gyro yaw-rate variance [(rad/s)^2]', low=0.0,
                                 high=1e3)
    ir_adc_ref_v: float = param(5.0, 'ADC reference voltage of the IR inputs [V]',
                                low=0.5, high=10.0)
    ir_calibration_voltage_v: tuple = param(list(_DEFAULT_CAL_VOLTAGES),
                                            'Sharp output voltages of the calibration '
                                            'points [V]', low=0.0, high=10.0)
    ir_calibration_distance_m: tuple = param(list(_DEFAULT_CAL_DISTANCES),
                                             'distances of the calibration points [m]',
                                             low=0.01, high=10.0)
    ir_min_range_m: float = param(0.10, 'shortest valid IR range [m]', low=0.0, high=10.0)
    ir_max_range_m: float = param(0.80, 'longest valid IR range [m]', low=0.01, high=10.0)
    ir_field_of_view_rad: float = param(0.1, 'field of view reported in sensor_msgs/Range '
                                        '[rad]', low=0.0, high=3.2)
    drive: DriveConfig = field(default_factory=DriveConfig)
    guard: GuardConfig = field(default_factory=GuardConfig)

    def __post_init__(self):
        if self.ir_min_range_m >= self.ir_max_range_m:
            raise ConfigError(f'ir_min_range_m: {self.ir_min_range_m} must be < '
                              f'ir_max_range_m ({self.ir_max_range_m})')
        SharpCalibration(self.ir_calibration_voltage_v, self.ir_calibration_distance_m)
        if self.link_timeout_s < 2.0 / self.telemetry_rate_hz:
            raise ConfigError(f'link_timeout_s: {self.link_timeout_s} s is shorter than two '
                              f'telemetry periods ({2.0 / self.telemetry_rate_hz:.3f} s)')
        if self.watchdog_s < 2.0 / self.command_rate_hz:
            raise ConfigError(f'watchdog_s: {self.watchdog_s} s is shorter than two command '
                              f'periods ({2.0 / self.command_rate_hz:.3f} s)')


# --------------------------------------------------------------------------- conversions
class SharpCalibration:
    """Sharp IR voltage -> distance by a calibration table.

    The sensor's voltage is close to linear in ``1 / distance``, so the table is interpolated
    linearly in that variable. Voltages above the table (nearer than its first point) give
    ``-inf``, below it (farther than its last point) ``+inf`` (REP 117).

    Parameters
    ----------
    voltages_v, distances_m : sequence of float, same length >= 2
        Calibration points; distances strictly increasing, voltages strictly decreasing.
    """

    def __init__(self, voltages_v, distances_m) -> None:
        v = np.asarray(voltages_v, dtype=float)
        d = np.asarray(distances_m, dtype=float)
        if v.shape != d.shape or v.size < 2:
            raise ConfigError(f'ir_calibration_voltage_v: needs as many points as '
                              f'ir_calibration_distance_m and at least 2, got {v.size} and '
                              f'{d.size}')
        if np.any(np.diff(d) <= 0.0) or np.any(d <= 0.0):
            raise ConfigError('ir_calibration_distance_m: distances must be > 0 and strictly '
                              'increasing')
        if np.any(np.diff(v) >= 0.0):
            raise ConfigError('ir_calibration_voltage_v: voltages must strictly decrease '
                              'with distance')
        self._v = v[::-1].copy()                 # increasing, for np.interp
        self._inv_d = (1.0 / d)[::-1].copy()

    def distance(self, voltage_v) -> np.ndarray:
        """Distance [m] (array) for voltages [V]; -inf too near, +inf too far."""
        volts = np.asarray(voltage_v, dtype=float)
        inv = np.interp(volts, self._v, self._inv_d)
        out = 1.0 / inv
        out = np.where(volts > self._v[-1], -np.inf, out)
        return np.where(volts < self._v[0], np.inf, out)

    def ranges(self, adc, adc_ref_v: float, adc_bits: int, min_range_m: float,
               max_range_m: float) -> np.ndarray:
        """Ranges [m] for raw ADC counts, clamped to REP 117 (-inf/+inf outside the span)."""
        volts = np.asarray(adc, dtype=float) * adc_ref_v / ((1 << adc_bits) - 1)
        d = self.distance(volts)
        d = np.where(d > max_range_m, np.inf, d)
        return np.where(d < min_range_m, -np.inf, d)


class StepRateConverter:
    """Twist -> wheel step rates [milli-steps/s] with wheel-rate and acceleration limits.

    The wheel rates of the inverse kinematics are scaled together (curvature kept) to the
    rate limit, then each is ramped towards its target by ``wheel_accel_max_rps2 * dt``.
    """

    def __init__(self, drive: DriveConfig) -> None:
        self.drive = drive
        self.rates_rps = np.zeros(2)

    def reset(self) -> None:
        """Start from standstill (after a reconnect or a disable)."""
        self.rates_rps = np.zeros(2)

    def target_rates(self, v: float, w: float) -> np.ndarray:
        """Wheel rates (right, left) [rad/s] for (v, w), limited in magnitude only."""
        d = self.drive
        rates = np.array([(v + w * d.half_track_m) / d.wheel_radius_m,
                          (v - w * d.half_track_m) / d.wheel_radius_m])
        peak = float(np.max(np.abs(rates)))
        if peak > d.wheel_rate_max_rps:
            rates *= d.wheel_rate_max_rps / peak
        return rates

    def convert(self, v: float, w: float, dt: float) -> tuple[int, int]:
        """Return the step rates (right, left) [milli-steps/s] for the next ``dt`` seconds."""
        target = self.target_rates(v, w)
        step = self.drive.wheel_accel_max_rps2 * max(dt, 0.0)
        self.rates_rps = self.rates_rps + np.clip(target - self.rates_rps, -step, step)
        return self.to_msps(self.rates_rps)

    def to_msps(self, rates_rps) -> tuple[int, int]:
        """Wheel rates [rad/s] -> integer milli-steps/s, as sent on the wire."""
        k = 1000.0 * self.drive.steps_per_rad
        lim = 0x7FFFFFFF
        return tuple(max(-lim, min(lim, int(round(float(r) * k)))) for r in rates_rps[:2])


def wrap_delta(new: int, old: int, bits: int) -> int:
    """Signed difference ``new - old`` of two ``bits``-bit wrapping counters."""
    half = 1 << (bits - 1)
    return ((new - old + half) % (1 << bits)) - half


class StepOdometry:
    """Dead reckoning from the step counters, yaw rate fused with the gyro.

    Per accepted telemetry frame: wheel angle increments from the step counter differences
    (24-bit counters, differences modulo 2^24) give the arc length ``ds = r (d_r + d_l) / 2``
    and the wheel yaw increment ``r (d_r - d_l) / (2 l)``; the yaw increment used is
    ``(1 - k)`` times that plus ``k`` times the (bias-corrected) mean gyro rate times the MCU
    time step, ``k = gyro_weight``. The pose is integrated at the mid-step heading. The gyro
    bias is tracked while both counters stand still.

    :meth:`check` is the plausibility test of docs/protocol.md (TELEMETRY): a frame it rejects
    must not be passed to :meth:`update`, so it never moves the pose.
    """

    def __init__(self, drive: DriveConfig, gyro_weight: float, bias_gain: float,
                 pose=(0.0, 0.0, 0.0)) -> None:
        self.drive = drive
        self.gyro_weight = gyro_weight
        self.bias_gain = bias_gain
        self.pose = np.array(pose, dtype=float)
        self.twist = np.zeros(2)
        self.gyro_bias = 0.0
        self.yaw_rate = 0.0
        self.resets = 0
        self._last: tuple[int, int, int] | None = None
        self._last_host_t = -math.inf

    def rebase(self) -> None:
        """Forget the last counters (the next frame only sets the baseline)."""
        self._last = None

    def check(self, steps_r: int, steps_l: int, mcu_time_ms: int, gyro_rps: float,
              host_t: float, max_step_rate: float) -> str:
        """Why the frame is implausible after the last accepted one ('' if it is not).

        Rejected: MCU time that does not advance or advances more than the host clock did
        (+ 0.5 s); a step change above ``1.5 max_step_rate dt + 10``; a yaw rate far above
        what the wheels can turn.
        """
        if not math.isfinite(gyro_rps):
            return 'gyro not finite'
        d = self.drive
        yaw_max = 2.0 * d.wheel_radius_m * max_step_rate / (d.steps_per_rad * d.half_track_m)
        if abs(gyro_rps) > yaw_max + 1.0:
            return f'yaw rate {gyro_rps:.2f} rad/s above {yaw_max + 1.0:.2f}'
        if self._last is None:
            return ''
        dt_ms = (mcu_time_ms - self._last[2]) % (1 << 24)
        if dt_ms == 0 or dt_ms > 1000.0 * (host_t - self._last_host_t) + 500.0:
            return f'MCU time step {dt_ms} ms'
        jump = max(abs(wrap_delta(steps_r, self._last[0], 24)),
                   abs(wrap_delta(steps_l, self._last[1], 24)))
        if jump > 1.5 * max_step_rate * dt_ms * 1e-3 + 10:
            return f'step jump {jump} in {dt_ms} ms'
        return ''

    def update(self, steps_r: int, steps_l: int, mcu_time_ms: int, gyro_rps: float,
               host_t: float = 0.0) -> bool:
        """Integrate one accepted telemetry frame; return False if it only set the baseline."""
        last = self._last
        self._last = (steps_r, steps_l, mcu_time_ms)
        self._last_host_t = host_t
        if last is None:
            return False
        d = self.drive
        dr = wrap_delta(steps_r, last[0], 24)
        dl = wrap_delta(steps_l, last[1], 24)
        dt = (mcu_time_ms - last[2]) % (1 << 24) * 1e-3
        if dt <= 0.0:
            return False
        ar, al = dr / d.steps_per_rad, dl / d.steps_per_rad
        ds = d.wheel_radius_m * (ar + al) / 2.0
        dphi_wheels = d.wheel_radius_m * (ar - al) / (2.0 * d.half_track_m)
        if dr == 0 and dl == 0:
            self.gyro_bias += self.bias_gain * (gyro_rps - self.gyro_bias)
        gyro = gyro_rps - self.gyro_bias
        dphi = (1.0 - self.gyro_weight) * dphi_wheels + self.gyro_weight * gyro * dt
        phi_mid = self.pose[2] + 0.5 * dphi
        self.pose = np.array([self.pose[0] + ds * math.cos(phi_mid),
                              self.pose[1] + ds * math.sin(phi_mid),
                              math.atan2(math.sin(self.pose[2] + dphi),
                                         math.cos(self.pose[2] + dphi))])
        self.twist = np.array([ds / dt, dphi / dt])
        self.yaw_rate = gyro
        return True


# --------------------------------------------------------------------------- serial I/O
@dataclass
class LinkCounters:
    """Counters of the serial port itself (the decoder has its own)."""

    opens: int = 0
    open_failures: int = 0
    disconnects: int = 0
    bytes_out: int = 0
    write_timeouts: int = 0
    frames_dropped_offline: int = 0


class SerialLink:
    """Own a serial port in a background thread; enqueue frames, drain decoded frames.

    Parameters
    ----------
    port, baud
        Device and baud rate (8N1).
    reconnect_period_s
        Time between attempts to open the port.
    read_timeout_s
        How long one read waits for data inside the I/O thread.
    """

    def __init__(self, port: str, baud: int, reconnect_period_s: float = 0.5,
                 read_timeout_s: float = 0.005) -> None:
        self.port = port
        self.baud = baud
        self.reconnect_period_s = reconnect_period_s
        self.read_timeout_s = read_timeout_s
        self.decoder = p.StreamDecoder(p.TO_HOST)
        self.counters = LinkCounters()
        self.last_error = ''
        self.generation = 0          # incremented on every successful open
        self._serial = None
        self._connected = False
        self._out: deque[bytes] = deque(maxlen=64)
        self._in: deque[tuple[float, p.Packet]] = deque(maxlen=1024)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def connected(self) -> bool:
        """True while the port is open."""
        return self._connected

    def start(self) -> 'SerialLink':
        """Start the I/O thread (it opens the port)."""
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name='serial-link', daemon=True)
        self._thread.start()
        return self

    def stop(self, final: bytes | None = None) -> None:
        """Stop the thread and close the port, writing ``final`` first if connected."""
        if final is not None:
            self.send(final)
            deadline = time.monotonic() + 0.2
            while self._out and self._connected and time.monotonic() < deadline:
                time.sleep(0.005)
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        self._close()

    def send(self, frame: bytes) -> bool:
        """Queue a frame for the port; False (and counted) if the port is not open."""
        if not self._connected:
            self.counters.frames_dropped_offline += 1
            return False
        with self._lock:
            self._out.append(frame)
        return True

    def drain(self) -> list[tuple[float, p.Packet]]:
        """Return the packets decoded since the last call, with their arrival times."""
        with self._lock:
            frames = list(self._in)
            self._in.clear()
        return frames

    # ------------------------------------------------------------------ thread
    def _open(self) -> bool:
        try:
            ser = serial.Serial(self.port, self.baud, bytesize=8, parity='N', stopbits=1,
                                timeout=self.read_timeout_s, write_timeout=0.2,
                                exclusive=True)
            ser.reset_input_buffer()
            ser.write(p.DELIMITER)        # end whatever partial frame the MCU holds
        except (serial.SerialException, OSError, ValueError) as exc:
            self.counters.open_failures += 1
            self.last_error = str(exc)
            return False
        self._serial = ser
        self.decoder.reset()
        with self._lock:
            self._out.clear()
        self.counters.opens += 1
        self.generation += 1
        self.last_error = ''
        self._connected = True
        return True

    def _close(self) -> None:
        ser, self._serial = self._serial, None
        was = self._connected
        self._connected = False
        if ser is not None:
            try:
                ser.close()
            except Exception:     # closing a vanished device may fail in any way; ignore
                pass
        if was:
            self.counters.disconnects += 1

    def _run(self) -> None:
        while not self._stop.is_set():
            if self._serial is None:
                if not self._open():
                    self._stop.wait(self.reconnect_period_s)
                continue
            try:
                self._io_once()
            except serial.SerialTimeoutException:
                self.counters.write_timeouts += 1
            except (serial.SerialException, OSError, ValueError, TypeError) as exc:
                # the device vanished (EIO) or was closed under us: drop it, retry later
                self.last_error = str(exc) or type(exc).__name__
                self._close()
                self._stop.wait(self.reconnect_period_s)

    def _io_once(self) -> None:
        ser = self._serial
        while True:
            with self._lock:
                frame = self._out.popleft() if self._out else None
            if frame is None:
                break
            ser.write(frame)
            self.counters.bytes_out += len(frame)
        waiting = ser.in_waiting
        data = ser.read(waiting if waiting else 1)
        if data:
            now = time.monotonic()
            frames = self.decoder.feed(data)
            if frames:
                with self._lock:
                    self._in.extend((now, f) for f in frames)


# --------------------------------------------------------------------------- session
@dataclass
class SessionCounters:
    """Counters of the bridge session."""

    commands_sent: int = 0
    rejected_cmds: int = 0
    cmd_timeouts: int = 0
    heartbeats_sent: int = 0
    telemetry: int = 0
    telemetry_rejected: int = 0
    link_downs: int = 0
    reconnects: int = 0
    faults: int = 0
    constants_mismatch: int = 0


@dataclass(frozen=True)
class TelemetrySample:
    """One accepted telemetry frame in SI units, ready to be published."""

    t: float
    pose: np.ndarray
    twist: np.ndarray
    yaw_rate: float
    ranges: np.ndarray
    status: int
    mcu_time_ms: int


def session_request(config: BridgeConfig) -> SessionRequest:
    """The SESSION_CONFIG the bridge asks for: its watchdog, telemetry rate and limits."""
    d = config.drive
    return SessionRequest(
        watchdog_ms=round(config.watchdog_s * 1000),
        telemetry_period_ms=round(1000.0 / config.telemetry_rate_hz),
        max_step_rate=min(math.ceil(d.wheel_rate_max_rps * d.steps_per_rad), 0xFFFF),
        max_step_accel_10=min(math.ceil(d.wheel_accel_max_rps2 * d.steps_per_rad / 10),
                              0xFFFF))


class BridgeCore:
    """The bridge's session logic (no ROS, no port: it talks to a :class:`SerialLink`).

    Parameters
    ----------
    config
        Bridge parameters.
    link
        The serial link (anything with ``send``, ``drain``, ``connected``, ``generation``,
        ``decoder``).
    link_key
        The robot's 32-byte link key.
    sensor_angles_rad, sensor_xy_m
        Mounting yaw and position of the IR sensors, for the safety guard (the positions for
        its footprint sweep).
    clock
        Monotonic time source [s].
    demo_key
        True if ``link_key`` is the public demo key (reported as a warning).
    random_bytes
        Source of the HELLO nonces.
    """

    def __init__(self, config: BridgeConfig, link, link_key: bytes,
                 sensor_angles_rad=SENSOR_YAWS, clock=time.monotonic, demo_key: bool = False,
                 random_bytes=os.urandom, sensor_xy_m=SENSOR_XY) -> None:
        self.link = link
        self.clock = clock
        self.demo_key = demo_key
        self.counters = SessionCounters()
        self.hostlink = HostLink(link_key, session_request(config), random_bytes)
        self.sent: deque[tuple[float, int, p.Command]] = deque(maxlen=100000)
        self.guard = SafetyGuard(config.guard, sensor_angles_rad, sensor_xy_m)
        self.last_fault: p.FaultReport | None = None
        self.last_status = 0
        self.mcu_counters: p.HeartbeatAck | None = None
        self.rtt_s = math.nan
        self.rtt_max_s = 0.0
        self.rtt_history: deque[float] = deque(maxlen=20)
        self.ranges = np.full(p.N_IR, np.nan)
        self.link_up = False
        self.last_rx: float = -math.inf
        self.link_changed_at = clock()
        self.last_rejection = ''
        self._rejected_in_row = 0
        self._boot_id: bytes | None = None
        self._generation = -1
        self._last_hello = -math.inf
        self._cmd = (0.0, 0.0)
        self._cmd_time = -math.inf
        self._fresh_after = math.inf       # cmd_vel must be newer than this to enable
        self._cmd_timed_out = True
        self._last_cmd_tick: float | None = None
        self.apply_config(config)

    @property
    def robot_info(self) -> p.RobotInfo | None:
        """The ROBOT_INFO of the current session (None while there is none)."""
        return self.hostlink.robot_info if self.hostlink.up else None

    def apply_config(self, config: BridgeConfig) -> None:
        """Use new parameters (runtime changes of the non read-only ones)."""
        self.config = config
        old = getattr(self, 'converter', None)
        self.converter = StepRateConverter(config.drive)
        if old is not None:                  # keep the ramp going through a change
            self.converter.rates_rps = old.rates_rps
        self.odometry = getattr(self, 'odometry', None) or StepOdometry(
            config.drive, config.gyro_weight, config.gyro_bias_gain,
            (config.initial_x_m, config.initial_y_m, config.initial_yaw_rad))
        self.odometry.drive = config.drive
        self.odometry.gyro_weight = config.gyro_weight
        self.odometry.bias_gain = config.gyro_bias_gain
        self.calibration = SharpCalibration(config.ir_calibration_voltage_v,
                                            config.ir_calibration_distance_m)
        self.guard.reconfigure(config.guard)

    # ------------------------------------------------------------------ inputs
    def on_cmd_vel(self, v: float, w: float) -> bool:
        """Take a velocity command; non-finite or absurd ones become zero and are counted."""
        now = self.clock()
        c = self.config
        ok = (math.isfinite(v) and math.isfinite(w) and abs(v) <= c.reject_linear_mps
              and abs(w) <= c.reject_angular_rps)
        if not ok:
            self.counters.rejected_cmds += 1
            v, w = 0.0, 0.0
        self._cmd = (float(v), float(w))
        self._cmd_time = now
        return ok

    def disable_motors(self) -> None:
        """Command zero with the motors disabled until a velocity command newer than now.

        The bridge node calls it when it is deactivated (and then forwards no commands).
        """
        self._cmd = (0.0, 0.0)
        self._fresh_after = self.clock()

    # ------------------------------------------------------------------ outputs
    def heartbeat(self) -> None:
        """Send a heartbeat (timer callback)."""
        if not self.link.connected:
            return
        wire = self.hostlink.heartbeat(self.clock())
        if wire is not None and self.link.send(wire):
            self.counters.heartbeats_sent += 1

    def goodbye_frame(self) -> bytes | None:
        """A COMMAND with ENABLE clear for shutdown (None without a session)."""
        made = self.hostlink.command(0, 0, 0, self.clock())
        return None if made is None else made[0]

    def command_tick(self) -> p.Command | None:
        """Send the guarded wheel command for now (timer callback); return it if sent."""
        now = self.clock()
        dt = 0.0 if self._last_cmd_tick is None else now - self._last_cmd_tick
        self._last_cmd_tick = now
        c = self.config
        stale = now - self._cmd_time > c.cmd_timeout_s
        if stale and not self._cmd_timed_out:
            self.counters.cmd_timeouts += 1
        self._cmd_timed_out = stale
        if not (self.link.connected and self.link_up):
            self.converter.reset()
            return None
        enable = self._cmd_time > self._fresh_after
        v, w = (0.0, 0.0) if stale or not enable else self._cmd
        v, w = self.guard.filter(v, w, self.ranges)
        if enable:
            rr, rl = self.converter.convert(v, w, dt)
        else:
            self.converter.reset()
            rr, rl = 0, 0
        flags = int(p.CommandFlags.ENABLE) if enable else 0
        counter = self.hostlink.tx_counter
        made = self.hostlink.command(flags, rr, rl, now)
        if made is None:
            return None
        wire, msg = made
        if self.link.send(wire):
            self.sent.append((now, counter, msg))
            self.counters.commands_sent += 1
            return msg
        return None

    def poll(self) -> list[TelemetrySample]:
        """Process received frames and the link state (timer callback); return telemetry."""
        now = self.clock()
        if self.link.generation != self._generation:      # the port was (re)opened
            if self._generation >= 0:
                self.counters.reconnects += 1
            self._generation = self.link.generation
            self._new_session_needed()
        samples = []
        for t, packet in self.link.drain():
            sample = self._on_packet(t, packet)
            if sample is not None:
                samples.append(sample)
        hl = self.hostlink
        up = self.link.connected and hl.up and now - self.last_rx <= self.config.link_timeout_s
        if up != self.link_up:
            self.link_up = up
            self.link_changed_at = now
            if not up:
                self.counters.link_downs += 1
                self.ranges = np.full(p.N_IR, np.nan)
            self._fresh_after = now          # after any outage: wait for a fresh command
        if self.link.connected:
            dead = hl.up and now - self.last_rx > self.config.link_timeout_s + \
                self.config.hello_retry_s
            retry = 2.0 if hl.problem else self.config.hello_retry_s
            if dead or hl.needs_rekey or (not hl.up and now - self._last_hello >= retry):
                self._last_hello = now
                self.link.send(hl.hello(now))
        return samples

    def _new_session_needed(self) -> None:
        # the odometry keeps its baseline: the robot MCU's counters survive a pulled USB
        # cable, so the motion during the outage is integrated when telemetry returns
        self.hostlink.drop()
        self._last_hello = -math.inf
        self._fresh_after = self.clock()
        self.converter.reset()

    def _on_packet(self, t: float, packet: p.Packet) -> TelemetrySample | None:
        replies, msg = self.hostlink.receive(packet, t)
        for frame in replies:
            self.link.send(frame)
        if msg is None:
            return None
        self.last_rx = max(self.last_rx, t)
        if isinstance(msg, p.RobotInfo):
            return self._on_robot_info(msg)
        if isinstance(msg, p.HeartbeatAck):
            rtt = ((int(t * 1000) - msg.host_time_ms) & 0xFFFFFFFF) * 1e-3
            if rtt < 60.0:
                self.rtt_s = rtt
                self.rtt_max_s = max(self.rtt_max_s, rtt)
                self.rtt_history.append(rtt)
            self.mcu_counters = msg
            return None
        if isinstance(msg, p.FaultReport):
            self.last_fault = msg
            self.counters.faults += 1
            return None
        if isinstance(msg, p.Telemetry):
            return self._on_telemetry(t, msg)
        return None

    def _on_robot_info(self, msg: p.RobotInfo) -> None:
        mismatch = self.constants_mismatch(msg)
        if mismatch:
            self.counters.constants_mismatch += 1
            self.hostlink.drop('the robot\'s constants differ from the parameters: '
                               + ', '.join(mismatch) + ' (fix drive.* or the firmware)')
            return None
        boot_id = self.hostlink.challenge.mcu_nonce[:4]
        if boot_id != self._boot_id:          # the MCU rebooted: its counters restarted
            self.odometry.rebase()
            self._boot_id = boot_id
        return None

    def _on_telemetry(self, t: float, msg: p.Telemetry) -> TelemetrySample | None:
        info = self.hostlink.robot_info
        gyro = msg.gyro_raw * info.gyro_lsb_urads * 1e-6
        why = self.odometry.check(msg.steps_r, msg.steps_l, msg.mcu_time_ms, gyro, t,
                                  info.max_step_rate)
        if why:
            self.counters.telemetry_rejected += 1
            self.last_rejection = why
            self._rejected_in_row += 1
            if self._rejected_in_row < 5:
                return None
            self.odometry.rebase()             # the MCU itself keeps disagreeing
            self.odometry.resets += 1
        self._rejected_in_row = 0
        self.counters.telemetry += 1
        self.last_status = msg.status
        self.odometry.update(msg.steps_r, msg.steps_l, msg.mcu_time_ms, gyro, t)
        c = self.config
        self.ranges = self.calibration.ranges(msg.ir_adc, c.ir_adc_ref_v, p.IR_BITS,
                                              c.ir_min_range_m, c.ir_max_range_m)
        return TelemetrySample(t, self.odometry.pose.copy(), self.odometry.twist.copy(),
                               self.odometry.yaw_rate, self.ranges.copy(), msg.status,
                               msg.mcu_time_ms)

    # ------------------------------------------------------------------ health
    def rtt_median_s(self) -> float:
        """Median of the last 20 heartbeat round trips [s] (NaN before the first)."""
        return float(np.median(self.rtt_history)) if self.rtt_history else math.nan

    def constants_mismatch(self, info: p.RobotInfo) -> list[str]:
        """Names of robot constants that differ between a ROBOT_INFO and the config."""
        d = self.config.drive
        out = []
        if info.steps_per_rev != d.steps_per_rev:
            out.append(f'steps_per_rev {info.steps_per_rev} != {d.steps_per_rev}')
        if info.microsteps != d.microsteps:
            out.append(f'microsteps {info.microsteps} != {d.microsteps}')
        if info.wheel_radius_10um != round(d.wheel_radius_m * 1e5):
            out.append(f'wheel_radius {info.wheel_radius_10um * 1e-5:.5f} m != '
                       f'{d.wheel_radius_m:.5f} m')
        if info.half_track_10um != round(d.half_track_m * 1e5):
            out.append(f'half_track {info.half_track_10um * 1e-5:.5f} m != '
                       f'{d.half_track_m:.5f} m')
        return out

    def health(self) -> tuple[str, str, dict[str, object]]:
        """Return (level 'ok'/'warn'/'error', message, key/values) for diagnostics."""
        link = self.link
        st = link.decoder.stats
        hl = self.hostlink
        hc = hl.counters
        mc = self.mcu_counters
        now = self.clock()
        values: dict[str, object] = {
            'link_up': self.link_up, 'port_open': link.connected, 'port': self.config.port,
            'protocol_version': p.PROTOCOL_VERSION, 'session': hl.state,
            'link_key': 'PUBLIC demo key' if self.demo_key else 'link_key_file',
            'frames_ok': hc.accepted, 'auth_failures': hc.auth_failures,
            'replayed': hc.replayed, 'unexpected': hc.unexpected, 'drops': hc.lost,
            'malformed': st.malformed + st.overlong, 'version_errors': st.version_errors,
            'resyncs': st.resyncs, 'handshakes': hc.handshakes, 'hellos_sent': hc.hellos,
            'auth_fail_notices': hc.auth_fail_notices,
            'telemetry_rejected': self.counters.telemetry_rejected,
            'last_telemetry_rejection': self.last_rejection,
            'rtt_ms': self.rtt_s * 1000.0, 'rtt_median_ms': self.rtt_median_s() * 1000.0,
            'rtt_max_ms': self.rtt_max_s * 1000.0,
            'clock_best_rtt_ms': hl.clock.best_rtt_s() * 1000.0,
            'mcu_rx_ok': mc.rx_ok if mc else 0, 'mcu_rx_auth': mc.rx_auth if mc else 0,
            'mcu_rx_replay': mc.rx_replay if mc else 0,
            'mcu_cmd_late': mc.cmd_late if mc else 0, 'mcu_cmd_bad': mc.cmd_bad if mc else 0,
            'commands_sent': self.counters.commands_sent,
            'rejected_cmds': self.counters.rejected_cmds,
            'cmd_timeouts': self.counters.cmd_timeouts,
            'link_downs': self.counters.link_downs, 'reconnects': self.counters.reconnects,
            'port_open_failures': link.counters.open_failures,
            'last_port_error': link.last_error,
            'mcu_status': f'0x{self.last_status:02x}',
            'motors_enabled': bool(self.last_status & p.Status.ENABLED),
            'last_fault': (p.FaultCode(self.last_fault.code).name
                           if self.last_fault and self.last_fault.code in
                           p.FaultCode._value2member_map_ else
                           (self.last_fault.code if self.last_fault else 'none')),
            'odom_resets': self.odometry.resets,
        }
        values.update(self.guard.status())
        if not link.connected:
            return 'error', f'link down: port {self.config.port} not open', values
        if not self.link_up:
            if now - hl.auth_fail_time < 3.0:
                return 'error', ('link down: the robot rejects our link key (AUTH_FAIL): '
                                 'link_key_file does not hold the key provisioned in the '
                                 'robot'), values
            if hl.problem:
                return 'error', f'link down: {hl.problem}', values
            if hc.auth_failures and now - self.last_rx > 2.0:
                return 'error', ('link down: frames fail authentication (a robot with '
                                 'another link key, or an impostor)'), values
            hint = ''
            if hc.hellos >= 3 and now - self.last_rx > 2.0:
                hint = (' (garbage only: wrong baud rate?)' if st.frames_bad else
                        ' (the robot does not answer: wrong baud rate, wrong port or no '
                        'firmware?)' if not st.bytes_in else '')
            return 'error', f'link down: no authenticated frame for > ' \
                f'{self.config.link_timeout_s} s' + hint, values
        if self.demo_key:
            return 'warn', 'link up with the PUBLIC demo link key: anyone in radio range ' \
                'can read and drive the robot (set link_key_file)', values
        if self.guard.state in ('slowing', 'stopped'):
            return 'warn', f'link up; safety guard {self.guard.state}', values
        if self.last_status & p.Status.WATCHDOG:
            return 'warn', 'link up; MCU watchdog stopped the motors', values
        if self.last_status & p.Status.CMD_REFUSED:
            return 'warn', 'link up; the MCU refused a command (out of the session bounds)', \
                values
        return 'ok', 'link up', values
