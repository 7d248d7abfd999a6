"""The MCU's EEPROM image holding the link key (docs/protocol.md section 5), as Intel HEX.

Layout: magic ``CPL2`` at 0x000, the 32-byte link key at 0x004, a 4-byte key check at 0x024
and the u32 boot counter at 0x028. ``avrdude -U eeprom:w:IMAGE.hex:i`` writes it. The image
holds the secret key: it is written with mode 0600 and belongs outside the repository.
"""

from __future__ import annotations

import os
from pathlib import Path

from chaos_patrol.link.crypto import LINK_KEY_BYTES, key_check

EEPROM_MAGIC = b'CPL2'
ADDR_MAGIC = 0x000
ADDR_KEY = 0x004
ADDR_CHECK = 0x024
ADDR_BOOT_COUNTER = 0x028
IMAGE_BYTES = 0x02C


def eeprom_bytes(link_key: bytes, boot_counter: int) -> bytes:
    """The 44 bytes of the key table."""
    if len(link_key) != LINK_KEY_BYTES:
        raise ValueError(f'the link key must be {LINK_KEY_BYTES} bytes')
    return (EEPROM_MAGIC + bytes(link_key) + key_check(link_key)
            + (boot_counter & 0xFFFFFFFF).to_bytes(4, 'little'))


def intel_hex(data: bytes, base: int = 0, record: int = 16) -> str:
    """Intel HEX text (data records of ``record`` bytes, then the end-of-file record)."""
    lines = []
    for off in range(0, len(data), record):
        chunk = data[off:off + record]
        addr = base + off
        rec = bytes((len(chunk), addr >> 8 & 0xFF, addr & 0xFF, 0)) + chunk
        lines.append(':' + rec.hex().upper() + f'{(-sum(rec)) & 0xFF:02X}')
    lines.append(':00000001FF')
    return '\n'.join(lines) + '\n'


def parse_intel_hex(text: str) -> dict[int, int]:
    """Address -> byte of the data records of an Intel HEX text (checksums verified)."""
    out = {}
    for n, line in enumerate(text.split(), 1):
        rec = bytes.fromhex(line.lstrip(':'))
        if sum(rec) & 0xFF:
            raise ValueError(f'line {n}: bad checksum')
        if rec[3] == 0:
            addr = rec[1] << 8 | rec[2]
            for i, b in enumerate(rec[4:4 + rec[0]]):
                out[addr + i] = b
    return out


def write_eeprom_image(path: str | os.PathLike, link_key: bytes, overwrite: bool = False,
                       boot_counter: int | None = None) -> Path:
    """Write the Intel-HEX image (mode 0600 from the start); the boot counter starts random."""
    path = Path(path)
    if boot_counter is None:
        boot_counter = int.from_bytes(os.urandom(4), 'little')
    flags = (os.O_WRONLY | os.O_CREAT | getattr(os, 'O_NOFOLLOW', 0)
             | (os.O_TRUNC if overwrite else os.O_EXCL))
    fd = os.open(path, flags, 0o600)
    try:
        os.fchmod(fd, 0o600)
        os.write(fd, intel_hex(eeprom_bytes(link_key, boot_counter)).encode('ascii'))
    finally:
        os.close(fd)
    return path
