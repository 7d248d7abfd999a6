"""Consistent Overhead Byte Stuffing (COBS) with a 0x00 frame delimiter.

COBS removes every zero byte from a packet at a cost of one byte per started block of 254,
so the zero byte can mark frame ends: a receiver that sees garbage only has to wait for the
next 0x00 to be back in sync. Packets of the link protocol are shorter than 254 bytes, so the
encoded form is exactly one byte longer than the packet.
"""

from __future__ import annotations


class CobsError(ValueError):
    """The bytes are not a valid COBS encoding."""


def cobs_encode(data: bytes | bytearray) -> bytes:
    """Encode ``data`` (any bytes) into a zero-free block, without the delimiter."""
    out = bytearray()
    block = bytearray()
    for byte in bytes(data):
        if byte == 0:
            out.append(len(block) + 1)
            out += block
            block.clear()
        else:
            block.append(byte)
            if len(block) == 254:
                out.append(255)
                out += block
                block.clear()
    out.append(len(block) + 1)
    out += block
    return bytes(out)


def cobs_decode(data: bytes | bytearray) -> bytes:
    """Decode a COBS block (without the delimiter); raise CobsError if it is not valid."""
    data = bytes(data)
    out = bytearray()
    i = 0
    n = len(data)
    if n == 0:
        raise CobsError('empty COBS block')
    while i < n:
        code = data[i]
        if code == 0:
            raise CobsError(f'zero byte at offset {i} inside a COBS block')
        end = i + code
        if end > n:
            raise CobsError(f'code byte {code} at offset {i} runs past the end ({n} bytes)')
        block = data[i + 1:end]
        if 0 in block:
            raise CobsError('zero byte inside a COBS block')
        out += block
        i = end
        if code != 255 and i < n:
            out.append(0)
    return bytes(out)
