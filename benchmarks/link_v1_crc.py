"""CRC-16/CCITT-FALSE, the checksum of every link frame.

Polynomial 0x1021, initial value 0xFFFF, no reflection, no final XOR; the check value of the
ASCII string ``123456789`` is 0x29B1. The table is the one an MCU would keep in flash
(512 bytes); a bitwise loop gives the same result in 30 bytes of code.
"""

from __future__ import annotations

POLY = 0x1021
INIT = 0xFFFF


def _make_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ POLY) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return tuple(table)


_TABLE = _make_table()


def crc16_ccitt(data: bytes | bytearray | memoryview, crc: int = INIT) -> int:
    """Return the CRC-16/CCITT-FALSE of ``data``, continuing from ``crc``."""
    table = _TABLE
    for byte in bytes(data):
        crc = ((crc << 8) & 0xFFFF) ^ table[(crc >> 8) ^ byte]
    return crc


def crc16_ccitt_bitwise(data: bytes | bytearray | memoryview, crc: int = INIT) -> int:
    """Bit-by-bit reference implementation (what a flash-starved MCU would run)."""
    for byte in bytes(data):
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ POLY) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc
