"""The cryptography of link protocol version 2 (docs/protocol.md, sections 1.2 and 1.4).

AES-128-CCM with a 4-byte tag (M = 4) and a 13-byte nonce (L = 2), and HKDF-SHA256 for the
HELLO key and the per-session keys, all from the well-kept ``cryptography`` package; this
module only fixes the parameters and the byte layouts, so that the C endpoint in
``firmware/core/`` can match it byte for byte.
"""

from __future__ import annotations

from dataclasses import dataclass

from cryptography.exceptions import InvalidTag
from cryptography.hazmat.primitives import hashes
from cryptography.hazmat.primitives.ciphers.aead import AESCCM
from cryptography.hazmat.primitives.kdf.hkdf import HKDF

LINK_KEY_BYTES = 32
NONCE_BYTES = 8               # host_nonce and mcu_nonce
MIC_BYTES = 4
CCM_NONCE_BYTES = 13
DIR_H2M = 0x00
DIR_M2H = 0x01
DIR_HELLO = 0x02
INFO_HELLO = b'chaos_patrol link v2 hello'
INFO_SESSION = b'chaos_patrol link v2 session'
INFO_KEY_CHECK = b'chaos_patrol link v2 key check'


class AuthError(ValueError):
    """A frame's MIC does not verify: forged, corrupted, or under another key."""


def hkdf_sha256(ikm: bytes, salt: bytes, info: bytes, length: int) -> bytes:
    """HKDF-SHA256 (RFC 5869); an empty salt is the RFC's string of 32 zero bytes."""
    return HKDF(algorithm=hashes.SHA256(), length=length, salt=salt or None,
                info=info).derive(bytes(ikm))


def hello_key(link_key: bytes) -> bytes:
    """K_hello, the 16-byte key of the HELLO MIC."""
    return hkdf_sha256(link_key, b'', INFO_HELLO, 16)


def key_check(link_key: bytes) -> bytes:
    """The 4-byte key check stored next to the key in the MCU's EEPROM."""
    return hkdf_sha256(link_key, b'', INFO_KEY_CHECK, 4)


@dataclass(frozen=True)
class SessionKeys:
    """The keys and IV of one session."""

    k_h2m: bytes
    k_m2h: bytes
    iv: bytes

    @classmethod
    def derive(cls, link_key: bytes, host_nonce: bytes, mcu_nonce: bytes) -> 'SessionKeys':
        """HKDF(link key, salt = host_nonce || mcu_nonce) -> K_h2m | K_m2h | IV."""
        if len(host_nonce) != NONCE_BYTES or len(mcu_nonce) != NONCE_BYTES:
            raise ValueError('host_nonce and mcu_nonce must be 8 bytes each')
        okm = hkdf_sha256(link_key, host_nonce + mcu_nonce, INFO_SESSION, 40)
        return cls(okm[:16], okm[16:32], okm[32:40])

    def __repr__(self) -> str:           # never print key material
        return 'SessionKeys(<secret>)'


def ccm_nonce(direction: int, counter: int, iv: bytes) -> bytes:
    """The 13-byte CCM nonce: direction | 32-bit counter LE | 8-byte IV."""
    return bytes((direction,)) + (counter & 0xFFFFFFFF).to_bytes(4, 'little') + bytes(iv)


class Ccm:
    """AES-128-CCM, M = 4, L = 2, under one key."""

    def __init__(self, key: bytes) -> None:
        if len(key) != 16:
            raise ValueError('AES-128 needs a 16-byte key')
        self._aead = AESCCM(bytes(key), tag_length=MIC_BYTES)

    def seal(self, nonce: bytes, plaintext: bytes, aad: bytes) -> bytes:
        """Return ciphertext || 4-byte MIC."""
        return self._aead.encrypt(bytes(nonce), bytes(plaintext), bytes(aad))

    def open(self, nonce: bytes, sealed: bytes, aad: bytes) -> bytes:
        """Return the plaintext of ciphertext || MIC; raise AuthError if the MIC fails."""
        try:
            return self._aead.decrypt(bytes(nonce), bytes(sealed), bytes(aad))
        except InvalidTag:
            raise AuthError('MIC does not verify') from None

    def __repr__(self) -> str:
        return 'Ccm(<secret>)'
