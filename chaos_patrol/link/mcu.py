"""The MCU endpoint of link protocol version 2, in Python (docs/protocol.md).

:class:`McuLink` is the same state machine as ``firmware/core/link.c``, statement for
statement where it matters (the C test driver and this class produce the same bytes for the
same inputs, ``test/test_link_c.py``): it takes received bytes, the MCU time in ms and entropy
from its caller, and gives back frames to send and the motor targets. The emulator wraps it
around the simulated robot. No I/O, no clock of its own.
"""

from __future__ import annotations

from dataclasses import dataclass

from chaos_patrol.link import protocol as p
from chaos_patrol.link.crypto import (DIR_H2M, DIR_M2H, AuthError, Ccm,
                                      SessionKeys, hello_key)

HELLO_MIN_INTERVAL_MS = 100
AUTH_FAIL_MIN_INTERVAL_MS = 500
COUNTER_LIMIT = 1 << 31


def _sat16(value: int) -> int:
    return min(value, 0xFFFF)


def _i32(value: int) -> int:
    value &= 0xFFFFFFFF
    return value - (1 << 32) if value & 0x80000000 else value


@dataclass(frozen=True)
class RobotConstants:
    """What the firmware knows of its robot (reported in CHALLENGE and ROBOT_INFO)."""

    steps_per_rev: int = 200
    microsteps: int = 8
    wheel_radius_10um: int = 3300
    half_track_10um: int = 9000
    gyro_lsb_urads: int = 1000
    max_step_rate: int = 3055           # hard limit [steps/s]
    max_step_accel_10: int = 1019       # hard limit [10 steps/s^2]
    fw_major: int = 2
    fw_minor: int = 0


@dataclass
class _Session:
    h2m: Ccm
    m2h: Ccm
    iv: bytes
    tx_ctr: int = 0
    rx_last: int = 0
    watchdog_ms: int = 0
    telemetry_period_ms: int = 0
    max_step_rate: int = 0
    max_step_accel_10: int = 0


@dataclass
class McuCounters:
    """What the MCU counts (reported in HEARTBEAT_ACK)."""

    rx_ok: int = 0          # authenticated frames of the current session
    rx_auth: int = 0        # MIC failures (and session frames without a session)
    rx_replay: int = 0      # not newer than the last accepted, or HELLO too soon
    cmd_late: int = 0
    cmd_bad: int = 0
    hellos: int = 0         # HELLOs that verified
    sessions: int = 0       # sessions confirmed
    malformed: int = 0      # framing errors (StreamDecoder)


class McuLink:
    """The protocol-v2 endpoint of the robot's MCU.

    Parameters
    ----------
    link_key
        The 32-byte link key from the EEPROM, or None if the EEPROM check failed (then every
        HELLO is answered with AUTH_FAIL and no session is ever made).
    boot_counter
        The EEPROM boot counter, already incremented and written back for this boot.
    robot
        The robot's constants and hard limits.
    """

    def __init__(self, link_key: bytes | None, boot_counter: int,
                 robot: RobotConstants = RobotConstants()) -> None:
        self.robot = robot
        self.link_key = bytes(link_key) if link_key is not None else None
        self.k_hello = Ccm(hello_key(self.link_key)) if link_key is not None else None
        self.boot_counter = boot_counter & 0xFFFFFFFF
        self.hello_count = 0
        self.entropy = 0
        self.decoder = p.StreamDecoder(p.TO_MCU)
        self.counters = McuCounters()
        self.session: _Session | None = None
        self.pending: _Session | None = None
        self.last_hello_ms: int | None = None
        self.last_auth_fail_ms: int | None = None
        self.enabled = False
        self.rate_msps = (0, 0)
        self.refused = False
        self.watchdog_tripped = False
        self.last_exec_ms: int | None = None
        self.faults_active = 0
        self.fault_counts = [0] * 16
        self.next_telemetry_ms = 0
        self.on_execute = None          # optional hook (msg, counter, now_ms), for tests

    # ------------------------------------------------------------------ helpers
    def add_entropy(self, value: int) -> None:
        """Mix 16 bits of timer jitter into the entropy pool (for the mcu_nonce)."""
        e = self.entropy
        self.entropy = (((e << 3) | (e >> 13)) & 0xFFFF) ^ (value & 0xFFFF)

    def _send(self, session: _Session, msg: p.Message) -> list[bytes]:
        if session.tx_ctr >= COUNTER_LIMIT:
            return []
        packet = p.seal(msg, session.tx_ctr, session.m2h, session.iv, DIR_M2H)
        session.tx_ctr += 1
        return [p.to_wire(packet)]

    def _stop_motors(self) -> None:
        self.enabled = False
        self.rate_msps = (0, 0)

    def raise_fault(self, code: int, detail: int) -> list[bytes]:
        """Set fault ``code`` active and report it (once: while active it is not resent)."""
        bit = 1 << (code - 1)
        if self.faults_active & bit:
            return []
        self.faults_active |= bit
        self.fault_counts[code] = _sat16(self.fault_counts[code] + 1)
        if self.session is None:
            return []
        detail = max(-0x8000, min(0x7FFF, detail))
        return self._send(self.session, p.FaultReport(code, self.faults_active & 0xFFFF,
                                                      self.fault_counts[code], detail))

    def status(self, board_bits: int = 0) -> int:
        """The telemetry status byte; ``board_bits`` are STALL / GYRO_ERROR / IR_ERROR."""
        s = board_bits & (p.Status.STALL | p.Status.GYRO_ERROR | p.Status.IR_ERROR)
        s |= p.Status.ENABLED if self.enabled else 0
        s |= p.Status.WATCHDOG if self.watchdog_tripped else 0
        s |= p.Status.FAULT if self.faults_active else 0
        s |= p.Status.CMD_REFUSED if self.refused else 0
        s |= p.Status.CONFIGURED if self.session is not None else 0
        return int(s)

    # ------------------------------------------------------------------ input
    def receive(self, data: bytes, now_ms: int) -> list[bytes]:
        """Consume bytes received at MCU time ``now_ms``; return the frames to send."""
        out: list[bytes] = []
        before = self.decoder.stats.frames_bad
        for packet in self.decoder.feed(data):
            out += self._packet(packet, now_ms & 0xFFFFFFFF)
        self.counters.malformed += self.decoder.stats.frames_bad - before
        return out

    def _packet(self, pk: p.Packet, now: int) -> list[bytes]:
        if pk.msg_type == p.MsgType.HELLO:
            return self._hello(pk, now)
        if pk.msg_type == p.MsgType.SESSION_CONFIG:
            return self._session_config(pk, now)
        s = self.session
        if s is None:
            self.counters.rx_auth += 1
            return []
        ctr = p.reconstruct_counter(s.rx_last, pk.ctr16)
        if ctr is None:
            self.counters.rx_replay += 1
            return []
        try:
            msg = pk.open(s.h2m, s.iv, DIR_H2M, ctr)
        except AuthError:
            self.counters.rx_auth += 1
            return []
        s.rx_last = ctr
        self.counters.rx_ok += 1
        if isinstance(msg, p.Command):
            return self._command(msg, ctr, now)
        c = self.counters
        return self._send(s, p.HeartbeatAck(msg.host_time_ms, now, _sat16(c.rx_ok),
                                            _sat16(c.rx_auth), _sat16(c.rx_replay),
                                            _sat16(c.cmd_late), _sat16(c.cmd_bad)))

    def _hello(self, pk: p.Packet, now: int) -> list[bytes]:
        try:
            if self.k_hello is None:
                raise AuthError('no key')
            msg = pk.open(self.k_hello, b'', 0, 0)
        except AuthError:
            self.counters.rx_auth += 1
            if self.last_auth_fail_ms is not None and \
                    (now - self.last_auth_fail_ms) & 0xFFFFFFFF < AUTH_FAIL_MIN_INTERVAL_MS:
                return []
            self.last_auth_fail_ms = now
            return [p.to_wire(p.seal(p.AuthFail(pk.clear), 0, None, b'', DIR_M2H))]
        if self.enabled or (self.last_hello_ms is not None and
                            (now - self.last_hello_ms) & 0xFFFFFFFF < HELLO_MIN_INTERVAL_MS):
            # while the motors run, a HELLO is not acted on: the key derivation would hold
            # the main loop (and the watchdog) for 72 ms on an AVR, and the real host only
            # sends HELLO when its link is down, when the watchdog has stopped the motors
            self.counters.rx_replay += 1
            return []
        if self.hello_count >= 0xFFFF:         # mcu_nonce space of this boot used up
            return []
        self.last_hello_ms = now
        self.counters.hellos += 1
        mcu_nonce = (self.boot_counter.to_bytes(4, 'little')
                     + self.hello_count.to_bytes(2, 'little')
                     + self.entropy.to_bytes(2, 'little'))
        self.hello_count += 1
        keys = SessionKeys.derive(self.link_key, msg.host_nonce, mcu_nonce)
        self.pending = _Session(Ccm(keys.k_h2m), Ccm(keys.k_m2h), keys.iv)
        r = self.robot
        return self._send(self.pending, p.Challenge(mcu_nonce, now, r.max_step_rate,
                                                    r.max_step_accel_10, r.fw_major,
                                                    r.fw_minor))

    def _session_config(self, pk: p.Packet, now: int) -> list[bytes]:
        pend = self.pending
        if pend is None or pk.ctr16 != 0:
            self.counters.rx_replay += 1
            return []
        try:
            msg = pk.open(pend.h2m, pend.iv, DIR_H2M, 0)
        except AuthError:
            self.counters.rx_auth += 1
            return []
        self.pending = None
        r = self.robot
        checks = ((p.WATCHDOG_MS_BOUNDS[0] <= msg.watchdog_ms <= p.WATCHDOG_MS_BOUNDS[1]),
                  (p.TELEMETRY_MS_BOUNDS[0] <= msg.telemetry_period_ms
                   <= p.TELEMETRY_MS_BOUNDS[1]),
                  1 <= msg.max_step_rate <= r.max_step_rate,
                  1 <= msg.max_step_accel_10 <= r.max_step_accel_10)
        for i, ok in enumerate(checks):
            if not ok:
                code = int(p.FaultCode.BAD_CONFIG)
                self.fault_counts[code] = _sat16(self.fault_counts[code] + 1)
                return self._send(pend, p.FaultReport(code, self.faults_active & 0xFFFF,
                                                      self.fault_counts[code], i + 1))
        pend.rx_last = 0
        pend.watchdog_ms = msg.watchdog_ms
        pend.telemetry_period_ms = msg.telemetry_period_ms
        pend.max_step_rate = msg.max_step_rate
        pend.max_step_accel_10 = msg.max_step_accel_10
        self.session = pend
        self.counters.sessions += 1
        self.counters.rx_ok = 1
        self._stop_motors()
        self.refused = False
        self.watchdog_tripped = False
        self.last_exec_ms = None
        self.next_telemetry_ms = (now + pend.telemetry_period_ms) & 0xFFFFFFFF
        return self._send(pend, p.RobotInfo(
            pend.watchdog_ms, pend.telemetry_period_ms, pend.max_step_rate,
            pend.max_step_accel_10, r.steps_per_rev, r.microsteps, p.N_IR, p.IR_BITS,
            r.wheel_radius_10um, r.half_track_10um, r.gyro_lsb_urads))

    def _refuse(self, detail: int) -> list[bytes]:
        self.counters.cmd_bad += 1
        self.refused = True
        self._stop_motors()
        return self.raise_fault(int(p.FaultCode.BAD_COMMAND), detail)

    def _command(self, msg: p.Command, ctr: int, now: int) -> list[bytes]:
        s = self.session
        ahead = _i32(msg.deadline_ms - now)
        if ahead < 0:
            self.counters.cmd_late += 1
            return []
        if ahead > p.DEADLINE_MAX_AHEAD_MS:
            return self._refuse(1)
        if msg.flags & ~p.COMMAND_FLAGS_MASK:
            return self._refuse(2)
        limit = 1000 * s.max_step_rate
        if abs(msg.rate_r_msps) > limit or abs(msg.rate_l_msps) > limit:
            return self._refuse(3)
        self.last_exec_ms = now
        self.watchdog_tripped = False
        self.refused = False
        self.faults_active &= ~((1 << (p.FaultCode.WATCHDOG - 1))
                                | (1 << (p.FaultCode.BAD_COMMAND - 1)))
        if msg.flags & p.CommandFlags.CLEAR_FAULTS:
            self.faults_active = 0
        self.enabled = bool(msg.flags & p.CommandFlags.ENABLE)
        self.rate_msps = (msg.rate_r_msps, msg.rate_l_msps) if self.enabled else (0, 0)
        if self.on_execute is not None:
            self.on_execute(msg, ctr, now)
        return []

    # ------------------------------------------------------------------ time
    def poll(self, now_ms: int) -> list[bytes]:
        """The watchdog rule at MCU time ``now_ms``; return the frames to send."""
        now = now_ms & 0xFFFFFFFF
        s = self.session
        if s is None or self.last_exec_ms is None or self.watchdog_tripped:
            return []
        elapsed = _i32(now - self.last_exec_ms)
        if elapsed <= s.watchdog_ms:
            return []
        self.watchdog_tripped = True
        self._stop_motors()
        return self.raise_fault(int(p.FaultCode.WATCHDOG), elapsed)

    def telemetry_due(self, now_ms: int) -> bool:
        """True (once per period) when a TELEMETRY frame should be sent."""
        s = self.session
        now = now_ms & 0xFFFFFFFF
        if s is None or _i32(now - self.next_telemetry_ms) < 0:
            return False
        self.next_telemetry_ms = (self.next_telemetry_ms + s.telemetry_period_ms) & 0xFFFFFFFF
        if _i32(now - self.next_telemetry_ms) >= 0:
            self.next_telemetry_ms = (now + s.telemetry_period_ms) & 0xFFFFFFFF
        return True

    def telemetry(self, now_ms: int, steps_r: int, steps_l: int, gyro_raw: int,
                  board_bits: int, ir_adc) -> list[bytes]:
        """Seal a TELEMETRY frame (counters wrap to 24 bits, gyro saturates to 16)."""
        if self.session is None:
            return []

        def i24(v: int) -> int:
            v &= 0xFFFFFF
            return v - (1 << 24) if v & 0x800000 else v
        msg = p.Telemetry(now_ms & 0xFFFFFF, i24(steps_r), i24(steps_l),
                          max(-0x8000, min(0x7FFF, int(gyro_raw))), self.status(board_bits),
                          tuple(max(0, min(1023, int(a))) for a in ir_adc))
        return self._send(self.session, msg)
