"""The binary link protocol between the laptop and the robot's MCUs (see docs/protocol.md).

A *packet* is ``version | type | seq | body | crc16`` (CRC-16/CCITT-FALSE over everything
before it, little-endian like every multi-byte field). On the wire it is COBS-encoded and
terminated by one 0x00 byte; a wire frame is at most 32 bytes so that it fits one NRF24L01
payload. Every message has a fixed body length, so a receiver checks, in this order, the
COBS block, the length, the CRC, the version, the type and the body length, and drops the
frame (counting why) at the first failure.

This module is pure Python (standard library only): the bridge node, the MCU emulator and
the tests share it.
"""

from __future__ import annotations

import dataclasses
import enum
import struct
from dataclasses import dataclass
from typing import ClassVar, Iterable, Union

from chaos_patrol.link.cobs import CobsError, cobs_decode, cobs_encode
from link_v1_crc import crc16_ccitt

PROTOCOL_VERSION = 1
MAX_WIRE_FRAME = 32           # bytes on the wire, delimiter included (one radio payload)
HEADER_SIZE = 3               # version, type, seq
CRC_SIZE = 2
MAX_BODY = MAX_WIRE_FRAME - 2 - HEADER_SIZE - CRC_SIZE   # COBS overhead 1 + delimiter 1
MAX_BLOCK = MAX_WIRE_FRAME - 1                           # COBS block without the delimiter
DELIMITER = b'\x00'
N_IR = 8
IR_BITS = 10


class ProtocolError(ValueError):
    """A packet or a message field is invalid."""


class CrcError(ProtocolError):
    """The CRC of a packet does not match its contents."""


class VersionError(ProtocolError):
    """The packet carries another protocol version."""


class MalformedError(ProtocolError):
    """The frame is not a valid COBS block, too short/long, or has an unknown type/length."""


class MsgType(enum.IntEnum):
    """Message type codes; bit 7 set means MCU -> host."""

    HELLO = 0x01
    COMMAND = 0x02
    HEARTBEAT = 0x03
    ROBOT_INFO = 0x81
    TELEMETRY = 0x82
    HEARTBEAT_ACK = 0x83
    FAULT = 0x84


class CommandFlags(enum.IntFlag):
    """Bits of ``Command.flags``."""

    ENABLE = 0x01
    CLEAR_FAULTS = 0x02


class Status(enum.IntFlag):
    """Bits of ``Telemetry.status``."""

    ENABLED = 0x01            # motor drivers enabled
    WATCHDOG = 0x02           # the command watchdog tripped; motors stopped until a command
    FAULT = 0x04              # a fault is active (see the last FAULT report)
    RATE_LIMITED = 0x08       # the last command was clipped to the robot's limits
    CONFIGURED = 0x10         # a HELLO was received since boot
    STALL = 0x20              # step loss detected
    GYRO_ERROR = 0x40         # angular-rate sensor not answering
    IR_ERROR = 0x80           # IR sensor MCU not answering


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


def _check_int(name: str, value: int, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ProtocolError(f'{name}: expected an integer, got {value!r}')
    if not low <= value <= high:
        raise ProtocolError(f'{name}: {value} is outside [{low}, {high}]')
    return value


_RANGES = {'B': (0, 0xFF), 'H': (0, 0xFFFF), 'h': (-0x8000, 0x7FFF),
           'I': (0, 0xFFFFFFFF), 'i': (-0x80000000, 0x7FFFFFFF)}


class _Message:
    """Fixed-layout message: ``FIELDS`` pairs field names with struct codes."""

    TYPE: ClassVar[MsgType]
    FIELDS: ClassVar[tuple[tuple[str, str], ...]]

    @classmethod
    def _struct(cls) -> struct.Struct:
        return struct.Struct('<' + ''.join(code for _, code in cls.FIELDS))

    @classmethod
    def body_size(cls) -> int:
        """Return the body length in bytes."""
        return cls._struct().size

    def pack(self) -> bytes:
        """Return the body bytes; raise ProtocolError naming a field out of range."""
        values = []
        for name, code in self.FIELDS:
            low, high = _RANGES[code]
            values.append(_check_int(f'{type(self).__name__}.{name}', int_or_raw(
                getattr(self, name)), low, high))
        return self._struct().pack(*values)

    @classmethod
    def unpack(cls, body: bytes) -> '_Message':
        """Build the message from its body bytes."""
        st = cls._struct()
        if len(body) != st.size:
            raise MalformedError(f'{cls.__name__}: body of {len(body)} bytes, '
                                 f'expected {st.size}')
        return cls(*st.unpack(body))


def int_or_raw(value):
    """Return ``int(value)`` for IntEnum/IntFlag members, the value itself otherwise."""
    if isinstance(value, enum.Enum):
        return int(value)
    return value


@dataclass(frozen=True)
class Hello(_Message):
    """Host -> MCU: start of a session, with the watchdog and telemetry period wanted."""

    TYPE: ClassVar[MsgType] = MsgType.HELLO
    FIELDS: ClassVar = (('nonce', 'H'), ('watchdog_ms', 'H'), ('telemetry_period_ms', 'H'))
    nonce: int
    watchdog_ms: int
    telemetry_period_ms: int


@dataclass(frozen=True)
class Command(_Message):
    """Host -> MCU: wheel step rates [milli-steps/s, microsteps included] and flags."""

    TYPE: ClassVar[MsgType] = MsgType.COMMAND
    FIELDS: ClassVar = (('flags', 'B'), ('rate_r_msps', 'i'), ('rate_l_msps', 'i'))
    flags: int
    rate_r_msps: int
    rate_l_msps: int

    @property
    def enable(self) -> bool:
        """True if the command enables the motors."""
        return bool(self.flags & CommandFlags.ENABLE)


@dataclass(frozen=True)
class Heartbeat(_Message):
    """Host -> MCU: keep-alive carrying the host clock, echoed for the round-trip time."""

    TYPE: ClassVar[MsgType] = MsgType.HEARTBEAT
    FIELDS: ClassVar = (('host_time_ms', 'I'),)
    host_time_ms: int


@dataclass(frozen=True)
class RobotInfo(_Message):
    """MCU -> host: answer to HELLO with the firmware version and the robot's constants."""

    TYPE: ClassVar[MsgType] = MsgType.ROBOT_INFO
    FIELDS: ClassVar = (('nonce', 'H'), ('fw_major', 'B'), ('fw_minor', 'B'),
                        ('steps_per_rev', 'H'), ('microsteps', 'B'), ('n_ir', 'B'),
                        ('adc_bits', 'B'), ('wheel_radius_10um', 'H'),
                        ('half_track_10um', 'H'), ('max_step_rate', 'H'),
                        ('max_step_accel_10', 'H'), ('gyro_lsb_urads', 'H'),
                        ('watchdog_ms', 'H'), ('telemetry_period_ms', 'H'))
    nonce: int
    fw_major: int
    fw_minor: int
    steps_per_rev: int
    microsteps: int
    n_ir: int
    adc_bits: int
    wheel_radius_10um: int
    half_track_10um: int
    max_step_rate: int
    max_step_accel_10: int
    gyro_lsb_urads: int
    watchdog_ms: int
    telemetry_period_ms: int


def pack_ir(values: Iterable[int]) -> bytes:
    """Pack 8 ADC readings of 10 bits into 10 bytes (reading i at bits 10i..10i+9, LE)."""
    values = tuple(values)
    if len(values) != N_IR:
        raise ProtocolError(f'ir_adc: expected {N_IR} readings, got {len(values)}')
    acc = 0
    for i, v in enumerate(values):
        _check_int(f'ir_adc[{i}]', v, 0, (1 << IR_BITS) - 1)
        acc |= v << (IR_BITS * i)
    return acc.to_bytes(N_IR * IR_BITS // 8, 'little')


def unpack_ir(data: bytes) -> tuple[int, ...]:
    """Inverse of :func:`pack_ir`."""
    acc = int.from_bytes(data, 'little')
    mask = (1 << IR_BITS) - 1
    return tuple((acc >> (IR_BITS * i)) & mask for i in range(N_IR))


@dataclass(frozen=True)
class Telemetry(_Message):
    """MCU -> host: step counters, IR ADC readings, mean yaw rate, status, last command."""

    TYPE: ClassVar[MsgType] = MsgType.TELEMETRY
    FIELDS: ClassVar = (('mcu_time_ms', 'H'), ('steps_r', 'i'), ('steps_l', 'i'),
                        ('gyro_raw', 'h'), ('status', 'B'), ('last_cmd_seq', 'B'))
    mcu_time_ms: int
    steps_r: int
    steps_l: int
    gyro_raw: int
    status: int
    last_cmd_seq: int
    ir_adc: tuple[int, ...] = (0,) * N_IR

    @classmethod
    def body_size(cls) -> int:
        """Return the body length in bytes (the IR block adds 10)."""
        return cls._struct().size + N_IR * IR_BITS // 8

    def pack(self) -> bytes:
        """Return the body: the fixed fields, then the packed IR readings."""
        return super().pack() + pack_ir(self.ir_adc)

    @classmethod
    def unpack(cls, body: bytes) -> 'Telemetry':
        """Build the telemetry from its body bytes."""
        st = cls._struct()
        if len(body) != cls.body_size():
            raise MalformedError(f'Telemetry: body of {len(body)} bytes, '
                                 f'expected {cls.body_size()}')
        return cls(*st.unpack(body[:st.size]), ir_adc=unpack_ir(body[st.size:]))


@dataclass(frozen=True)
class HeartbeatAck(_Message):
    """MCU -> host: heartbeat echo, MCU uptime and the MCU's receive counters."""

    TYPE: ClassVar[MsgType] = MsgType.HEARTBEAT_ACK
    FIELDS: ClassVar = (('host_time_ms', 'I'), ('uptime_ms', 'I'), ('rx_ok', 'H'),
                        ('rx_bad', 'H'))
    host_time_ms: int
    uptime_ms: int
    rx_ok: int
    rx_bad: int


@dataclass(frozen=True)
class FaultReport(_Message):
    """MCU -> host: a fault was raised (sent once per new fault)."""

    TYPE: ClassVar[MsgType] = MsgType.FAULT
    FIELDS: ClassVar = (('code', 'B'), ('active', 'H'), ('count', 'H'), ('detail', 'h'))
    code: int
    active: int
    count: int
    detail: int


Message = Union[Hello, Command, Heartbeat, RobotInfo, Telemetry, HeartbeatAck, FaultReport]
MESSAGES: dict[int, type] = {cls.TYPE: cls for cls in (
    Hello, Command, Heartbeat, RobotInfo, Telemetry, HeartbeatAck, FaultReport)}


@dataclass(frozen=True)
class Frame:
    """A decoded packet: sequence number and message."""

    seq: int
    msg: Message


def wire_size(msg_type: type) -> int:
    """Return the size on the wire of a message class, delimiter included."""
    return msg_type.body_size() + HEADER_SIZE + CRC_SIZE + 2


def encode_packet(msg: Message, seq: int, version: int = PROTOCOL_VERSION) -> bytes:
    """Return the raw packet (before COBS) of ``msg`` with sequence number ``seq``."""
    _check_int('seq', seq, 0, 255)
    _check_int('version', version, 0, 255)
    head = bytes((version, int(msg.TYPE), seq)) + msg.pack()
    return head + crc16_ccitt(head).to_bytes(2, 'little')


def encode(msg: Message, seq: int, version: int = PROTOCOL_VERSION) -> bytes:
    """Return the wire frame of ``msg``: COBS(packet) followed by the 0x00 delimiter."""
    wire = cobs_encode(encode_packet(msg, seq, version)) + DELIMITER
    if len(wire) > MAX_WIRE_FRAME:   # a layout bug, not an input error
        raise ProtocolError(f'{type(msg).__name__}: {len(wire)} bytes exceed one payload')
    return wire


def decode_block(block: bytes) -> Frame:
    """Decode one COBS block (the bytes between two delimiters) into a Frame.

    Raises
    ------
    MalformedError, CrcError, VersionError
        Checked in that order: COBS/length, CRC, version, then type and body length.
    """
    if len(block) > MAX_BLOCK:
        raise MalformedError(f'block of {len(block)} bytes exceeds {MAX_BLOCK}')
    try:
        packet = cobs_decode(block)
    except CobsError as exc:
        raise MalformedError(str(exc)) from None
    if len(packet) < HEADER_SIZE + CRC_SIZE:
        raise MalformedError(f'packet of {len(packet)} bytes is too short')
    if crc16_ccitt(packet[:-CRC_SIZE]) != int.from_bytes(packet[-CRC_SIZE:], 'little'):
        raise CrcError('CRC mismatch')
    version, msg_type, seq = packet[0], packet[1], packet[2]
    if version != PROTOCOL_VERSION:
        raise VersionError(f'protocol version {version}, expected {PROTOCOL_VERSION}')
    cls = MESSAGES.get(msg_type)
    if cls is None:
        raise MalformedError(f'unknown message type 0x{msg_type:02x}')
    return Frame(seq, cls.unpack(packet[HEADER_SIZE:-CRC_SIZE]))


@dataclass
class DecoderStats:
    """Counters of a :class:`StreamDecoder`."""

    bytes_in: int = 0
    frames_ok: int = 0
    crc_errors: int = 0
    malformed: int = 0
    version_errors: int = 0
    overlong: int = 0
    resyncs: int = 0

    @property
    def frames_bad(self) -> int:
        """Return the number of dropped frames of every kind."""
        return self.crc_errors + self.malformed + self.version_errors + self.overlong

    def as_dict(self) -> dict[str, int]:
        """Return the counters (and ``frames_bad``) as a dict."""
        out = dataclasses.asdict(self)
        out['frames_bad'] = self.frames_bad
        return out


class StreamDecoder:
    """Incremental decoder: bytes in, valid frames out; resyncs on the next 0x00.

    A block longer than :data:`MAX_BLOCK` without a delimiter is garbage: the decoder drops
    it and everything up to the next 0x00 (counted once in ``overlong``). After any dropped
    data, the next valid frame counts one ``resync``. Empty blocks (0x00 0x00) are ignored, so
    a sender may flush the receiver with a lone delimiter.
    """

    def __init__(self) -> None:
        self.stats = DecoderStats()
        self._buf = bytearray()
        self._hunting = False
        self._in_sync = True

    def reset(self) -> None:
        """Forget any partial frame (e.g. after the port was reopened); keep the counters."""
        self._buf.clear()
        self._hunting = False
        self._in_sync = True

    def feed(self, data: bytes | bytearray) -> list[Frame]:
        """Consume ``data``; return the frames completed by it, in order."""
        out: list[Frame] = []
        data = bytes(data)
        self.stats.bytes_in += len(data)
        start = 0
        n = len(data)
        while start < n:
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

    def _finish(self, out: list[Frame]) -> None:
        if self._hunting:
            self._hunting = False
            return
        if not self._buf:
            return
        block = bytes(self._buf)
        self._buf.clear()
        try:
            frame = decode_block(block)
        except CrcError:
            self.stats.crc_errors += 1
        except VersionError:
            self.stats.version_errors += 1
        except MalformedError:
            self.stats.malformed += 1
        else:
            self.stats.frames_ok += 1
            if not self._in_sync:
                self.stats.resyncs += 1
                self._in_sync = True
            out.append(frame)
            return
        self._in_sync = False


class SeqCounter:
    """Count frames lost in a stream from the gaps of its 8-bit sequence numbers."""

    def __init__(self) -> None:
        self.last: int | None = None
        self.lost = 0
        self.duplicates = 0

    def reset(self) -> None:
        """Forget the last sequence number (new session); keep the counters."""
        self.last = None

    def update(self, seq: int) -> int:
        """Record ``seq``; return how many frames were lost just before it."""
        if self.last is None:
            self.last = seq
            return 0
        gap = (seq - self.last) & 0xFF
        if gap == 0:
            self.duplicates += 1
            return 0
        self.last = seq
        if gap > 128:    # older than the last one: reordered or replayed, not a loss
            self.duplicates += 1
            return 0
        self.lost += gap - 1
        return gap - 1


def seq_newer(seq: int, last: int) -> bool:
    """True if 8-bit ``seq`` is 1..127 steps after ``last`` (the MCU's acceptance rule)."""
    return 1 <= ((seq - last) & 0xFF) <= 127
