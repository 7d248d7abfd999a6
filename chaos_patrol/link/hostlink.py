"""The laptop endpoint of link protocol version 2 (docs/protocol.md), without I/O or ROS.

:class:`HostLink` runs the handshake (HELLO, CHALLENGE, SESSION_CONFIG, ROBOT_INFO), keeps
the session's counters, authenticates and decrypts what the MCU sends, seals what the host
sends, and estimates the MCU clock from round trips (:class:`McuClock`) to put a deadline on
every command. What it hands back has passed the counter and MIC checks; the content checks
that need the robot model (telemetry plausibility) are the bridge's.
"""

from __future__ import annotations

import math
import os
from collections import deque
from dataclasses import dataclass

from chaos_patrol.link import protocol as p
from chaos_patrol.link.crypto import DIR_H2M, DIR_M2H, AuthError, Ccm, SessionKeys, hello_key

REKEY_COUNTER = 1 << 30


class McuClock:
    """MCU time from round trips, with a min-RTT filter over the last ``window`` samples.

    A sample is (host send time, host receive time, MCU time in the answer); its offset
    estimate is ``mcu - (t1 + t2) / 2`` with uncertainty ``(t2 - t1) / 2``; the sample with the
    smallest round trip wins, so queueing delays do not bias the clock.
    """

    def __init__(self, window: int = 20) -> None:
        self.samples: deque[tuple[float, float]] = deque(maxlen=window)   # (rtt_s, offset_ms)

    def reset(self) -> None:
        """Forget every sample (a new MCU boot may have another epoch)."""
        self.samples.clear()

    def add(self, t_sent: float, t_received: float, mcu_time_ms: int) -> None:
        """Record one round trip (host times in s, MCU time in ms)."""
        rtt = t_received - t_sent
        if rtt < 0.0:
            return
        self.samples.append((rtt, mcu_time_ms - 500.0 * (t_sent + t_received)))

    @property
    def valid(self) -> bool:
        """True once a sample exists."""
        return bool(self.samples)

    def best_rtt_s(self) -> float:
        """The smallest round trip in the window [s] (NaN before the first)."""
        return min(s[0] for s in self.samples) if self.samples else math.nan

    def mcu_now_ms(self, t_host: float) -> int:
        """Estimated MCU time [ms, u32] at host time ``t_host`` [s]."""
        offset = min(self.samples)[1]
        return int(round(1000.0 * t_host + offset)) & 0xFFFFFFFF


@dataclass
class HostCounters:
    """What the host endpoint counts."""

    hellos: int = 0
    handshakes: int = 0          # sessions confirmed by ROBOT_INFO
    sent: int = 0
    accepted: int = 0            # authenticated frames received
    lost: int = 0                # counter gaps between accepted frames
    replayed: int = 0            # not newer than the last accepted: dropped before crypto
    auth_failures: int = 0       # MIC failed
    unexpected: int = 0          # authenticated but not valid in this state
    auth_fail_notices: int = 0   # AUTH_FAIL answering our latest HELLO
    config_mismatch: int = 0     # ROBOT_INFO / limits that differ from what we asked


@dataclass(frozen=True)
class SessionRequest:
    """The session parameters the host asks for (SESSION_CONFIG)."""

    watchdog_ms: int
    telemetry_period_ms: int
    max_step_rate: int
    max_step_accel_10: int


class HostLink:
    """The host side of one link: handshake, counters, seal/open, MCU clock.

    Parameters
    ----------
    link_key
        The robot's 32-byte link key.
    request
        The session parameters to ask for.
    random_bytes
        Source of the host nonces (``os.urandom``; fixed in byte-equality tests).
    """

    def __init__(self, link_key: bytes, request: SessionRequest,
                 random_bytes=os.urandom) -> None:
        self.link_key = bytes(link_key)
        self.k_hello = Ccm(hello_key(self.link_key))
        self.request = request
        self.random_bytes = random_bytes
        self.counters = HostCounters()
        self.clock = McuClock()
        self.state = 'idle'            # idle | hello | config | up
        self.problem = ''              # why the last handshake failed (for diagnostics)
        self.host_nonce = b''
        self.hello_time = -math.inf
        self.auth_fail_time = -math.inf
        self.challenge: p.Challenge | None = None
        self.robot_info: p.RobotInfo | None = None
        self._keys: SessionKeys | None = None
        self._h2m: Ccm | None = None
        self._m2h: Ccm | None = None
        self._tx_ctr = 0
        self._rx_last = 0
        self._heartbeats: dict[int, float] = {}

    def __repr__(self) -> str:
        return f'HostLink(state={self.state!r})'

    @property
    def up(self) -> bool:
        """True while a confirmed session exists."""
        return self.state == 'up'

    @property
    def tx_counter(self) -> int:
        """Next transmit counter of the session."""
        return self._tx_ctr

    def drop(self, problem: str = '') -> None:
        """Forget the session (the port closed, the link died or the robot misbehaved)."""
        self.state = 'idle'
        self.problem = problem
        self._keys = self._h2m = self._m2h = None
        self._heartbeats.clear()

    # ------------------------------------------------------------------ output
    def hello(self, now: float) -> bytes:
        """Start a handshake: return the HELLO frame (a fresh host nonce)."""
        self.drop(self.problem)
        self.host_nonce = bytes(self.random_bytes(8))
        self.state = 'hello'
        self.hello_time = now
        self.counters.hellos += 1
        self.counters.sent += 1
        return p.to_wire(p.seal(p.Hello(self.host_nonce), 0, self.k_hello, b'', DIR_H2M))

    def _seal(self, msg: p.Message) -> bytes | None:
        if self._h2m is None or self._tx_ctr >= REKEY_COUNTER:
            return None
        wire = p.to_wire(p.seal(msg, self._tx_ctr, self._h2m, self._keys.iv, DIR_H2M))
        self._tx_ctr += 1
        self.counters.sent += 1
        return wire

    @property
    def needs_rekey(self) -> bool:
        """True when the counter is close to its limit: start a new handshake."""
        return self._tx_ctr >= REKEY_COUNTER

    def command(self, flags: int, rate_r_msps: int, rate_l_msps: int, now: float
                ) -> tuple[bytes, p.Command] | None:
        """Seal a COMMAND with deadline = estimated MCU now + 100 ms (None: no session)."""
        if not self.up or not self.clock.valid:
            return None
        deadline = (self.clock.mcu_now_ms(now) + p.DEADLINE_AHEAD_MS) & 0xFFFFFFFF
        msg = p.Command(flags, rate_r_msps, rate_l_msps, deadline)
        wire = self._seal(msg)
        return None if wire is None else (wire, msg)

    def heartbeat(self, now: float) -> bytes | None:
        """Seal a HEARTBEAT (None: no session)."""
        if not self.up:
            return None
        stamp = int(now * 1000) & 0xFFFFFFFF
        wire = self._seal(p.Heartbeat(stamp))
        if wire is not None:
            self._heartbeats[stamp] = now
            while len(self._heartbeats) > 16:
                self._heartbeats.pop(next(iter(self._heartbeats)))
        return wire

    # ------------------------------------------------------------------ input
    def receive(self, packet: p.Packet, t: float) -> tuple[list[bytes], p.Message | None]:
        """Handle a packet received at host time ``t``.

        Returns (frames to send, the authenticated message or None). AUTH_FAIL is returned
        too (unauthenticated: a hint for the diagnostics only).
        """
        kind = packet.msg_type
        if kind == p.MsgType.AUTH_FAIL:
            msg = packet.open(None, b'', DIR_M2H, 0)
            if self.state == 'hello' and msg.host_nonce == self.host_nonce:
                self.counters.auth_fail_notices += 1
                self.auth_fail_time = t
            return [], None
        if kind == p.MsgType.CHALLENGE:
            return self._challenge(packet, t)
        if self._m2h is None or self.state not in ('config', 'up'):
            self.counters.unexpected += 1
            return [], None
        ctr = p.reconstruct_counter(self._rx_last, packet.ctr16)
        if ctr is None:
            self.counters.replayed += 1
            return [], None
        try:
            msg = packet.open(self._m2h, self._keys.iv, DIR_M2H, ctr)
        except AuthError:
            self.counters.auth_failures += 1
            return [], None
        self.counters.lost += ctr - self._rx_last - 1
        self._rx_last = ctr
        self.counters.accepted += 1
        if self.state == 'config':
            return self._confirm(msg)
        if isinstance(msg, p.RobotInfo):          # only valid inside the handshake
            self.counters.unexpected += 1
            return [], None
        if isinstance(msg, p.HeartbeatAck):
            sent = self._heartbeats.pop(msg.host_time_ms, None)
            if sent is not None:
                self.clock.add(sent, t, msg.mcu_time_ms)
        return [], msg

    def _challenge(self, packet: p.Packet, t: float):
        if self.state != 'hello':
            self.counters.unexpected += 1
            return [], None
        mcu_nonce = packet.clear
        keys = SessionKeys.derive(self.link_key, self.host_nonce, mcu_nonce)
        m2h = Ccm(keys.k_m2h)
        if packet.ctr16 != 0:
            self.counters.auth_failures += 1
            return [], None
        try:
            msg = packet.open(m2h, keys.iv, DIR_M2H, 0)
        except AuthError:
            self.counters.auth_failures += 1
            return [], None
        self.counters.accepted += 1
        self.challenge = msg
        r = self.request
        if r.max_step_rate > msg.max_step_rate or r.max_step_accel_10 > msg.max_step_accel_10:
            self.counters.config_mismatch += 1
            self.drop(f'the robot\'s hard limits (max_step_rate {msg.max_step_rate}, '
                      f'max_step_accel_10 {msg.max_step_accel_10}) are below the parameters '
                      f'({r.max_step_rate}, {r.max_step_accel_10}): lower '
                      f'drive.wheel_rate_max_rps / drive.wheel_accel_max_rps2')
            return [], None
        self._keys, self._h2m, self._m2h = keys, Ccm(keys.k_h2m), m2h
        self._tx_ctr, self._rx_last = 0, 0
        self.clock.reset()
        self.clock.add(self.hello_time, t, msg.mcu_time_ms)
        self.state = 'config'
        frame = self._seal(p.SessionConfig(r.watchdog_ms, r.telemetry_period_ms,
                                           r.max_step_rate, r.max_step_accel_10))
        return [frame], None

    def _confirm(self, msg: p.Message):
        if isinstance(msg, p.FaultReport) and msg.code == p.FaultCode.BAD_CONFIG:
            self.counters.config_mismatch += 1
            field = ('watchdog_ms', 'telemetry_period_ms', 'max_step_rate',
                     'max_step_accel_10')
            name = field[msg.detail - 1] if 1 <= msg.detail <= 4 else str(msg.detail)
            self.drop(f'the robot refused the session: {name} out of its bounds')
            return [], msg
        if not isinstance(msg, p.RobotInfo):
            self.counters.unexpected += 1
            return [], None
        r = self.request
        asked = (r.watchdog_ms, r.telemetry_period_ms, r.max_step_rate, r.max_step_accel_10)
        got = (msg.watchdog_ms, msg.telemetry_period_ms, msg.max_step_rate,
               msg.max_step_accel_10)
        if got != asked or msg.n_ir != p.N_IR or msg.adc_bits != p.IR_BITS:
            self.counters.config_mismatch += 1
            self.drop(f'the robot reports session values {got} (n_ir {msg.n_ir}, adc_bits '
                      f'{msg.adc_bits}) instead of {asked}: dropped the session')
            return [], None
        self.robot_info = msg
        self.state = 'up'
        self.problem = ''
        self.counters.handshakes += 1
        return [], msg
