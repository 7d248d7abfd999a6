"""The codec of link protocol version 2 between the laptop and the robot (docs/protocol.md).

A *packet* is ``version | type | ctr16 | body | mic``: the 4 header bytes travel in clear and
are the associated data of AES-128-CCM; the body is a clear part (the nonces of HELLO and
CHALLENGE) followed by ciphertext; the 4-byte MIC authenticates it. On the wire the packet is
COBS-encoded and ended by one 0x00, at most 32 bytes (one NRF24L01 payload).

This module knows the layouts (fixed per type), builds and opens packets under given keys and
counters, and splits a byte stream into packets; the session state (which key, which counter,
what is newer) belongs to the endpoints (:mod:`chaos_patrol.link.hostlink` and
:mod:`chaos_patrol.link.mcu`). No ROS, no I/O.
"""

from __future__ import annotations

import dataclasses
import enum
from dataclasses import dataclass
from typing import ClassVar, Iterable, Union

from chaos_patrol.link.cobs import CobsError, cobs_decode, cobs_encode
from chaos_patrol.link.crypto import DIR_HELLO, MIC_BYTES, NONCE_BYTES, Ccm, ccm_nonce

PROTOCOL_VERSION = 2
MAX_WIRE_FRAME = 32           # bytes on the wire, delimiter included (one radio payload)
HEADER_SIZE = 4               # version, type, ctr16
MAX_PACKET = MAX_WIRE_FRAME - 2
MAX_BODY = MAX_PACKET - HEADER_SIZE - MIC_BYTES
MAX_BLOCK = MAX_WIRE_FRAME - 1
DELIMITER = b'\x00'
N_IR = 8
IR_BITS = 10
WATCHDOG_MS_BOUNDS = (50, 300)
TELEMETRY_MS_BOUNDS = (20, 1000)
DEADLINE_AHEAD_MS = 100       # what the host sends: estimated MCU now + this
DEADLINE_MAX_AHEAD_MS = 250   # what the MCU accepts at most


class ProtocolError(ValueError):
    """A packet or a message field is invalid."""


class VersionError(ProtocolError):
    """The packet carries another protocol version."""


class MalformedError(ProtocolError):
    """Not a valid COBS block, too long, or an unknown type / wrong body length."""


class MsgType(enum.IntEnum):
    """Message type codes; bit 7 set means MCU -> host."""

    HELLO = 0x01
    COMMAND = 0x02
    HEARTBEAT = 0x03
    SESSION_CONFIG = 0x04
    ROBOT_INFO = 0x81
    TELEMETRY = 0x82
    HEARTBEAT_ACK = 0x83
    FAULT = 0x84
    CHALLENGE = 0x85
    AUTH_FAIL = 0x86


class CommandFlags(enum.IntFlag):
    """Bits of ``Command.flags``; the others must be 0."""

    ENABLE = 0x01
    CLEAR_FAULTS = 0x02


COMMAND_FLAGS_MASK = 0x03


class Status(enum.IntFlag):
    """Bits of ``Telemetry.status``."""

    ENABLED = 0x01            # motor drivers enabled
    WATCHDOG = 0x02           # the command watchdog tripped; motors stopped until a command
    FAULT = 0x04              # a fault is active (see the last FAULT report)
    CMD_REFUSED = 0x08        # the last command was refused (out of the session's bounds)
    CONFIGURED = 0x10         # always set: telemetry exists only in a session
    STALL = 0x20              # step loss detected
    GYRO_ERROR = 0x40         # angular-rate sensor not answering
    IR_ERROR = 0x80           # an IR input is out of its range


class FaultCode(enum.IntEnum):
    """Codes of ``FaultReport.code``; active-fault bit ``1 << (code - 1)``."""

    WATCHDOG = 1
    DRIVER = 2
    STALL = 3
    GYRO = 4
    IR = 5
    RADIO = 6
    BAD_COMMAND = 7
    VERSION = 8
    BROWNOUT = 9
    BAD_CONFIG = 10


# field kinds: (size, signed); 'n8' is 8 raw bytes, 'ir' the 10-byte packed IR block
_KINDS = {'u8': (1, False), 'u16': (2, False), 'i16': (2, True), 'u24': (3, False),
          'i24': (3, True), 'u32': (4, False), 'i32': (4, True), 'n8': (NONCE_BYTES, None),
          'ir': (N_IR * IR_BITS // 8, None)}


def _check_int(name: str, value, bits: int, signed: bool) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ProtocolError(f'{name}: expected an integer, got {value!r}')
    low, high = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if signed else (0, (1 << bits) - 1)
    if not low <= value <= high:
        raise ProtocolError(f'{name}: {value} is outside [{low}, {high}]')
    return value


def pack_ir(values: Iterable[int]) -> bytes:
    """Pack 8 ADC readings of 10 bits into 10 bytes (reading i at bits 10i..10i+9, LE)."""
    values = tuple(values)
    if len(values) != N_IR:
        raise ProtocolError(f'ir_adc: expected {N_IR} readings, got {len(values)}')
    acc = 0
    for i, v in enumerate(values):
        _check_int(f'ir_adc[{i}]', v, IR_BITS, False)
        acc |= v << (IR_BITS * i)
    return acc.to_bytes(N_IR * IR_BITS // 8, 'little')


def unpack_ir(data: bytes) -> tuple[int, ...]:
    """Inverse of :func:`pack_ir`."""
    acc = int.from_bytes(data, 'little')
    mask = (1 << IR_BITS) - 1
    return tuple((acc >> (IR_BITS * i)) & mask for i in range(N_IR))


class _Message:
    """Fixed-layout message: ``FIELDS`` pairs field names with kinds; the first ``CLEAR``
    body bytes travel in clear, the rest is encrypted."""

    TYPE: ClassVar[MsgType]
    FIELDS: ClassVar[tuple[tuple[str, str], ...]]
    CLEAR: ClassVar[int] = 0

    @classmethod
    def body_size(cls) -> int:
        """Return the body length in bytes."""
        return sum(_KINDS[kind][0] for _, kind in cls.FIELDS)

    def pack(self) -> bytes:
        """Return the body bytes; raise ProtocolError naming a field out of range."""
        out = bytearray()
        for name, kind in self.FIELDS:
            size, signed = _KINDS[kind]
            value = getattr(self, name)
            label = f'{type(self).__name__}.{name}'
            if kind == 'n8':
                if not isinstance(value, (bytes, bytearray)) or len(value) != size:
                    raise ProtocolError(f'{label}: expected {size} bytes')
                out += value
            elif kind == 'ir':
                out += pack_ir(value)
            else:
                value = _check_int(label, int(value) if isinstance(value, enum.Enum)
                                   else value, 8 * size, signed)
                out += value.to_bytes(size, 'little', signed=signed)
        return bytes(out)

    @classmethod
    def unpack(cls, body: bytes) -> '_Message':
        """Build the message from its body bytes."""
        if len(body) != cls.body_size():
            raise MalformedError(f'{cls.__name__}: body of {len(body)} bytes, '
                                 f'expected {cls.body_size()}')
        values = []
        pos = 0
        for _, kind in cls.FIELDS:
            size, signed = _KINDS[kind]
            chunk = body[pos:pos + size]
            pos += size
            if kind == 'n8':
                values.append(bytes(chunk))
            elif kind == 'ir':
                values.append(unpack_ir(chunk))
            else:
                values.append(int.from_bytes(chunk, 'little', signed=signed))
        return cls(*values)


@dataclass(frozen=True)
class Hello(_Message):
    """Host -> MCU: a fresh host nonce, authenticated under K_hello (no ciphertext)."""

    TYPE: ClassVar[MsgType] = MsgType.HELLO
    FIELDS: ClassVar = (('host_nonce', 'n8'),)
    CLEAR: ClassVar[int] = NONCE_BYTES
    host_nonce: bytes


@dataclass(frozen=True)
class Command(_Message):
    """Host -> MCU: wheel step rates [milli-steps/s, microsteps included], flags, deadline."""

    TYPE: ClassVar[MsgType] = MsgType.COMMAND
    FIELDS: ClassVar = (('flags', 'u8'), ('rate_r_msps', 'i32'), ('rate_l_msps', 'i32'),
                        ('deadline_ms', 'u32'))
    flags: int
    rate_r_msps: int
    rate_l_msps: int
    deadline_ms: int

    @property
    def enable(self) -> bool:
        """True if the command enables the motors."""
        return bool(self.flags & CommandFlags.ENABLE)


@dataclass(frozen=True)
class Heartbeat(_Message):
    """Host -> MCU: keep-alive carrying the host clock, echoed for the round-trip time."""

    TYPE: ClassVar[MsgType] = MsgType.HEARTBEAT
    FIELDS: ClassVar = (('host_time_ms', 'u32'),)
    host_time_ms: int


@dataclass(frozen=True)
class SessionConfig(_Message):
    """Host -> MCU: the bounded parameters of the pending session."""

    TYPE: ClassVar[MsgType] = MsgType.SESSION_CONFIG
    FIELDS: ClassVar = (('watchdog_ms', 'u16'), ('telemetry_period_ms', 'u16'),
                        ('max_step_rate', 'u16'), ('max_step_accel_10', 'u16'))
    watchdog_ms: int
    telemetry_period_ms: int
    max_step_rate: int
    max_step_accel_10: int


@dataclass(frozen=True)
class RobotInfo(_Message):
    """MCU -> host: the session values in effect and the robot's constants."""

    TYPE: ClassVar[MsgType] = MsgType.ROBOT_INFO
    FIELDS: ClassVar = (('watchdog_ms', 'u16'), ('telemetry_period_ms', 'u16'),
                        ('max_step_rate', 'u16'), ('max_step_accel_10', 'u16'),
                        ('steps_per_rev', 'u16'), ('microsteps', 'u8'), ('n_ir', 'u8'),
                        ('adc_bits', 'u8'), ('wheel_radius_10um', 'u16'),
                        ('half_track_10um', 'u16'), ('gyro_lsb_urads', 'u16'))
    watchdog_ms: int
    telemetry_period_ms: int
    max_step_rate: int
    max_step_accel_10: int
    steps_per_rev: int
    microsteps: int
    n_ir: int
    adc_bits: int
    wheel_radius_10um: int
    half_track_10um: int
    gyro_lsb_urads: int


@dataclass(frozen=True)
class Telemetry(_Message):
    """MCU -> host: clock, step counters (24 bit), mean yaw rate, status, IR ADC readings."""

    TYPE: ClassVar[MsgType] = MsgType.TELEMETRY
    FIELDS: ClassVar = (('mcu_time_ms', 'u24'), ('steps_r', 'i24'), ('steps_l', 'i24'),
                        ('gyro_raw', 'i16'), ('status', 'u8'), ('ir_adc', 'ir'))
    mcu_time_ms: int
    steps_r: int
    steps_l: int
    gyro_raw: int
    status: int
    ir_adc: tuple[int, ...] = (0,) * N_IR


@dataclass(frozen=True)
class HeartbeatAck(_Message):
    """MCU -> host: heartbeat echo, the MCU clock and the MCU's receive counters."""

    TYPE: ClassVar[MsgType] = MsgType.HEARTBEAT_ACK
    FIELDS: ClassVar = (('host_time_ms', 'u32'), ('mcu_time_ms', 'u32'), ('rx_ok', 'u16'),
                        ('rx_auth', 'u16'), ('rx_replay', 'u16'), ('cmd_late', 'u16'),
                        ('cmd_bad', 'u16'))
    host_time_ms: int
    mcu_time_ms: int
    rx_ok: int
    rx_auth: int
    rx_replay: int
    cmd_late: int
    cmd_bad: int


@dataclass(frozen=True)
class FaultReport(_Message):
    """MCU -> host: a fault was raised (sent once per new fault)."""

    TYPE: ClassVar[MsgType] = MsgType.FAULT
    FIELDS: ClassVar = (('code', 'u8'), ('active', 'u16'), ('count', 'u16'), ('detail', 'i16'))
    code: int
    active: int
    count: int
    detail: int


@dataclass(frozen=True)
class Challenge(_Message):
    """MCU -> host: the MCU nonce in clear, its clock and hard limits encrypted."""

    TYPE: ClassVar[MsgType] = MsgType.CHALLENGE
    FIELDS: ClassVar = (('mcu_nonce', 'n8'), ('mcu_time_ms', 'u32'), ('max_step_rate', 'u16'),
                        ('max_step_accel_10', 'u16'), ('fw_major', 'u8'), ('fw_minor', 'u8'))
    CLEAR: ClassVar[int] = NONCE_BYTES
    mcu_nonce: bytes
    mcu_time_ms: int
    max_step_rate: int
    max_step_accel_10: int
    fw_major: int
    fw_minor: int


@dataclass(frozen=True)
class AuthFail(_Message):
    """MCU -> host, clear and unauthenticated: the HELLO with this nonce failed its MIC."""

    TYPE: ClassVar[MsgType] = MsgType.AUTH_FAIL
    FIELDS: ClassVar = (('host_nonce', 'n8'),)
    CLEAR: ClassVar[int] = NONCE_BYTES
    host_nonce: bytes


Message = Union[Hello, Command, Heartbeat, SessionConfig, RobotInfo, Telemetry, HeartbeatAck,
                FaultReport, Challenge, AuthFail]
MESSAGES: dict[int, type] = {cls.TYPE: cls for cls in (
    Hello, Command, Heartbeat, SessionConfig, RobotInfo, Telemetry, HeartbeatAck,
    FaultReport, Challenge, AuthFail)}
TO_MCU = frozenset(t for t in MESSAGES if not t & 0x80)
TO_HOST = frozenset(t for t in MESSAGES if t & 0x80)


def has_mic(msg_type: int) -> bool:
    """Every packet has a MIC except AUTH_FAIL."""
    return msg_type != MsgType.AUTH_FAIL


def packet_size(cls: type) -> int:
    """Packet length (before COBS) of a message class."""
    return HEADER_SIZE + cls.body_size() + (MIC_BYTES if has_mic(cls.TYPE) else 0)


def wire_size(cls: type) -> int:
    """Size on the wire of a message class, COBS byte and delimiter included."""
    return packet_size(cls) + 2


def header(msg_type: int, counter: int) -> bytes:
    """The 4 clear header bytes (the AAD) for a message type and a full counter."""
    return bytes((PROTOCOL_VERSION, int(msg_type))) + (counter & 0xFFFF).to_bytes(2, 'little')


def hello_nonce(host_nonce: bytes) -> bytes:
    """The CCM nonce of the HELLO MIC: 0x02 | host_nonce | 00000000."""
    return bytes((DIR_HELLO,)) + bytes(host_nonce) + b'\x00' * 4


def seal(msg: Message, counter: int, ccm: Ccm | None, iv: bytes, direction: int) -> bytes:
    """Return the packet of ``msg`` sent with full counter ``counter`` under ``ccm``/``iv``.

    HELLO is authenticated under K_hello with its own nonce (pass the K_hello ``Ccm``);
    AUTH_FAIL has no MIC (``ccm`` is ignored).
    """
    _check_int('counter', counter, 32, False)
    body = msg.pack()
    head = header(msg.TYPE, counter)
    clear, secret = body[:msg.CLEAR], body[msg.CLEAR:]
    if msg.TYPE == MsgType.AUTH_FAIL:
        return head + clear
    if msg.TYPE == MsgType.HELLO:
        return head + clear + ccm.seal(hello_nonce(msg.host_nonce), b'', head)
    return head + clear + ccm.seal(ccm_nonce(direction, counter, iv), secret, head)


def to_wire(packet: bytes) -> bytes:
    """COBS(packet) followed by the delimiter."""
    wire = cobs_encode(packet) + DELIMITER
    if len(wire) > MAX_WIRE_FRAME:        # a layout bug, not an input error
        raise ProtocolError(f'{len(wire)} bytes exceed one radio payload')
    return wire


@dataclass(frozen=True)
class Packet:
    """A packet that passed the framing checks, not yet authenticated."""

    msg_type: int
    ctr16: int
    header: bytes
    clear: bytes
    sealed: bytes        # ciphertext || MIC (empty for AUTH_FAIL)

    @property
    def cls(self) -> type:
        """The message class of the packet's type."""
        return MESSAGES[self.msg_type]

    def open(self, ccm: Ccm | None, iv: bytes, direction: int, counter: int) -> Message:
        """Verify and decrypt under the given key and full counter; raise AuthError."""
        cls = self.cls
        if self.msg_type == MsgType.AUTH_FAIL:
            return cls.unpack(self.clear)
        if self.msg_type == MsgType.HELLO:
            ccm.open(hello_nonce(self.clear), self.sealed, self.header)
            return cls.unpack(self.clear)
        plain = ccm.open(ccm_nonce(direction, counter, iv), self.sealed, self.header)
        return cls.unpack(self.clear + plain)

    def raw(self) -> bytes:
        """The packet bytes."""
        return self.header + self.clear + self.sealed


def parse_packet(packet: bytes, accept: frozenset = frozenset(MESSAGES)) -> Packet:
    """Split a decoded packet, checking version, type and length (framing rules 3-4)."""
    if len(packet) < HEADER_SIZE:
        raise MalformedError(f'packet of {len(packet)} bytes is too short')
    if packet[0] != PROTOCOL_VERSION:
        raise VersionError(f'protocol version {packet[0]}, expected {PROTOCOL_VERSION}')
    msg_type = packet[1]
    if msg_type not in accept:
        raise MalformedError(f'unexpected message type 0x{msg_type:02x}')
    cls = MESSAGES[msg_type]
    if len(packet) != packet_size(cls):
        raise MalformedError(f'{cls.__name__}: packet of {len(packet)} bytes, expected '
                             f'{packet_size(cls)}')
    return Packet(msg_type, int.from_bytes(packet[2:4], 'little'), bytes(packet[:4]),
                  bytes(packet[4:4 + cls.CLEAR]), bytes(packet[4 + cls.CLEAR:]))


def decode_block(block: bytes, accept: frozenset = frozenset(MESSAGES)) -> Packet:
    """Decode one COBS block (the bytes between two delimiters) into a :class:`Packet`."""
    if len(block) > MAX_BLOCK:
        raise MalformedError(f'block of {len(block)} bytes exceeds {MAX_BLOCK}')
    try:
        packet = cobs_decode(block)
    except CobsError as exc:
        raise MalformedError(str(exc)) from None
    return parse_packet(packet, accept)


def reconstruct_counter(last: int, ctr16: int) -> int | None:
    """Full counter of a received ``ctr16`` given the last accepted one, or None if not newer.

    SRTP-style: the value with these low 16 bits that lies 1..32767 after ``last``.
    """
    d = (ctr16 - last) & 0xFFFF
    if d == 0 or d >= 0x8000:
        return None
    return last + d


@dataclass
class DecoderStats:
    """Framing counters of a :class:`StreamDecoder` (authentication is counted elsewhere)."""

    bytes_in: int = 0
    packets: int = 0
    malformed: int = 0
    version_errors: int = 0
    overlong: int = 0
    resyncs: int = 0

    @property
    def frames_bad(self) -> int:
        """Frames dropped by the framing rules."""
        return self.malformed + self.version_errors + self.overlong

    def as_dict(self) -> dict[str, int]:
        """Return the counters (and ``frames_bad``) as a dict."""
        out = dataclasses.asdict(self)
        out['frames_bad'] = self.frames_bad
        return out


class StreamDecoder:
    """Incremental framing: bytes in, well-formed packets out; resyncs on the next 0x00.

    A block longer than :data:`MAX_BLOCK` without a delimiter is garbage: the decoder drops it
    and everything up to the next 0x00 (``overlong``). After dropped data, the next good packet
    counts one ``resync``. Empty blocks (a lone 0x00) are ignored.

    Parameters
    ----------
    accept
        The message types this end receives (:data:`TO_MCU` or :data:`TO_HOST`).
    """

    def __init__(self, accept: frozenset = frozenset(MESSAGES)) -> None:
        self.accept = accept
        self.stats = DecoderStats()
        self._buf = bytearray()
        self._hunting = False
        self._in_sync = True

    def reset(self) -> None:
        """Forget any partial frame (the port was reopened); keep the counters."""
        self._buf.clear()
        self._hunting = False
        self._in_sync = True

    def feed(self, data: bytes | bytearray) -> list[Packet]:
        """Consume ``data``; return the packets completed by it, in order."""
        out: list[Packet] = []
        data = bytes(data)
        self.stats.bytes_in += len(data)
        start = 0
        while start < len(data):
            end = data.find(0, start)
            if end < 0:
                self._append(data[start:])
                break
            self._append(data[start:end])
            self._finish(out)
            start = end + 1
        return out

    def _append(self, chunk: bytes) -> None:
        if self._hunting:
            return
        self._buf += chunk
        if len(self._buf) > MAX_BLOCK:
            self.stats.overlong += 1
            self._buf.clear()
            self._hunting = True
            self._in_sync = False

    def _finish(self, out: list[Packet]) -> None:
        if self._hunting:
            self._hunting = False
            return
        if not self._buf:
            return
        block = bytes(self._buf)
        self._buf.clear()
        try:
            packet = decode_block(block, self.accept)
        except VersionError:
            self.stats.version_errors += 1
        except MalformedError:
            self.stats.malformed += 1
        else:
            self.stats.packets += 1
            if not self._in_sync:
                self.stats.resyncs += 1
                self._in_sync = True
            out.append(packet)
            return
        self._in_sync = False
