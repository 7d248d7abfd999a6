"""Secret key files and key derivation (HKDF-SHA256, RFC 5869, standard library only).

The key is 32 bytes, stored in a file as 64 hex digits or as 32 raw bytes. Nothing here ever
returns or prints the key or a derived value in a message: errors name the file, not its
contents.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import stat
from pathlib import Path

import numpy as np

KEY_BYTES = 32

#: Built-in demo key, used when no key file is configured. Public, so not a secret at all.
DEMO_KEY = hashlib.sha256(b'chaos_patrol public demo key - not secret').digest()

#: Built-in demo link key (robot_emulator and serial_bridge_node without link_key_file).
#: Public: anyone with this package can read and drive a robot that uses it.
DEMO_LINK_KEY = hashlib.sha256(b'chaos_patrol public demo link key - not secret').digest()

DEMO_LINK_KEY_WARNING = ('no link_key_file configured: the link uses the built-in PUBLIC demo '
                         'link key; anyone in radio range can read and drive the robot. Create '
                         'one with "chaos_patrol_keygen --link KEYFILE --eeprom IMAGE.hex", '
                         'flash the image into the robot and set link_key_file.')

DEMO_KEY_WARNING = ('no key_file configured: using the built-in PUBLIC demo key. The patrol '
                    'path is predictable by anyone who has this package. Create a key with '
                    '"chaos_patrol_keygen KEYFILE" and set the key_file parameter.')


def demo_key_refused(parameter: str) -> str:
    """The start-up error of a node whose key ``parameter`` is empty where demo keys are off."""
    what = ('chaos_patrol_keygen --link KEYFILE --eeprom IMAGE.hex (and flash the image)'
            if parameter == 'link_key_file' else 'chaos_patrol_keygen KEYFILE')
    return (f"parameter '{parameter}' is empty and allow_demo_keys is false: this "
            f'configuration refuses the PUBLIC demo key. Create a key with "{what}" and set '
            f"{parameter} (or allow_demo_keys: true for a bench test)")


class KeyFileError(ValueError):
    """A key file is missing, malformed or has unsafe permissions."""


def load_key(path: str | os.PathLike, allow_insecure_permissions: bool = False) -> bytes:
    """Read a 256-bit key from ``path`` (64 hex digits, or 32 raw bytes).

    Raises
    ------
    KeyFileError
        If the file cannot be read, is readable by group or others (unless
        ``allow_insecure_permissions``), or does not hold exactly 256 bits.

    A leading ``~`` is expanded to the user's home, as a shell would.
    """
    path = Path(path).expanduser()
    try:
        st = path.stat()
    except OSError as exc:
        raise KeyFileError(f'key file {path}: cannot access ({exc.strerror})') from None
    if not stat.S_ISREG(st.st_mode):
        raise KeyFileError(f'key file {path}: not a regular file')
    if st.st_mode & (stat.S_IRWXG | stat.S_IRWXO) and not allow_insecure_permissions:
        raise KeyFileError(
            f'key file {path}: permissions {stat.S_IMODE(st.st_mode):04o} let group or others '
            'access it; run "chmod 600" on it (or set allow_insecure_key_permissions)')
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise KeyFileError(f'key file {path}: cannot read ({exc.strerror})') from None
    if len(data) == KEY_BYTES:
        return data
    text = data.strip()
    try:
        key = bytes.fromhex(text.decode('ascii'))
    except (UnicodeDecodeError, ValueError):
        key = b''
    if len(key) != KEY_BYTES:
        raise KeyFileError(f'key file {path}: expected 64 hex digits or {KEY_BYTES} raw bytes '
                           f'(a 256-bit key), found {len(data)} bytes that are neither')
    return key


def write_new_key(path: str | os.PathLike, overwrite: bool = False) -> Path:
    """Create a fresh random key file (hex, mode 0600) and return its path.

    The file is created with ``O_EXCL`` and mode 0600 from the start, so the key is never
    readable by others, not even briefly; a symbolic link is never followed. With
    ``overwrite`` an existing file is truncated and set to mode 0600 before the key is written.
    A leading ``~`` is expanded, and missing folders are created with mode 0700.

    Raises
    ------
    KeyFileError
        If the file exists (without ``overwrite``) or cannot be created.
    """
    path = Path(path).expanduser()
    try:
        path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
    except OSError as exc:
        raise KeyFileError(f'key file {path}: cannot create its folder ({exc.strerror})') \
            from None
    flags = (os.O_WRONLY | os.O_CREAT | getattr(os, 'O_NOFOLLOW', 0)
             | (os.O_TRUNC if overwrite else os.O_EXCL))
    try:
        fd = os.open(path, flags, 0o600)
    except FileExistsError:
        raise KeyFileError(f'key file {path}: already exists (use --force to replace it)') \
            from None
    except OSError as exc:
        raise KeyFileError(f'key file {path}: cannot create ({exc.strerror})') from None
    try:
        os.fchmod(fd, 0o600)
        os.write(fd, (os.urandom(KEY_BYTES).hex() + '\n').encode('ascii'))
        os.fsync(fd)
    finally:
        os.close(fd)
    return path


def hkdf(key: bytes, info: bytes, length: int, salt: bytes = b'chaos_patrol v1') -> bytes:
    """HKDF-SHA256 (RFC 5869): derive ``length`` bytes bound to the context ``info``."""
    prk = hmac.new(salt, key, hashlib.sha256).digest()
    out = b''
    block = b''
    counter = 1
    while len(out) < length:
        block = hmac.new(prk, block + info + bytes([counter]), hashlib.sha256).digest()
        out += block
        counter += 1
    return out[:length]


def derive_uniform(key: bytes, label: str, n: int) -> np.ndarray:
    """Derive ``n`` numbers uniform in [0, 1) from the key for the purpose ``label``."""
    raw = hkdf(key, label.encode('utf-8'), 8 * n)
    ints = np.frombuffer(raw, dtype='>u8').astype(np.float64)
    return ints / 2.0 ** 64


def derive_rng(key: bytes, label: str) -> np.random.Generator:
    """Return a numpy generator seeded from the key for the purpose ``label``."""
    seed = int.from_bytes(hkdf(key, label.encode('utf-8'), 32), 'big')
    return np.random.default_rng(seed)


def epoch_key(key: bytes, epoch: int) -> bytes:
    """Return the 256-bit key of re-keying epoch ``epoch`` (epoch 0 is the key itself).

    Later epochs are HKDF outputs bound to the epoch number, so learning the generator state
    of one epoch tells nothing about the next, and no epoch key reveals the master key.
    """
    if epoch < 0:
        raise ValueError(f'epoch must be >= 0, got {epoch!r}')
    if epoch == 0:
        return bytes(key)
    return hkdf(key, b'epoch/' + int(epoch).to_bytes(8, 'big'), KEY_BYTES)


#: Length of a start nonce [bytes]: 128 random bits, so two starts never share one.
START_NONCE_BYTES = 16


def new_start_nonce() -> bytes:
    """A fresh random start nonce from the operating system (``os.urandom``)."""
    return os.urandom(START_NONCE_BYTES)


def start_key(key: bytes, nonce: bytes) -> bytes:
    """Return the 256-bit key of one start: HKDF of the key bound to the start ``nonce``.

    Every start of a patrol draws a fresh nonce, so two starts with one key give paths as
    unrelated as two keys, and an observer of earlier patrols learns nothing about the next.
    An empty nonce returns the key itself (reproducible offline runs and tests).
    """
    if not nonce:
        return bytes(key)
    return hkdf(key, b'start/' + bytes(nonce), KEY_BYTES)


def derive_permutation(key: bytes, label: str, n: int) -> np.ndarray:
    """Return a key-derived permutation of ``range(n)`` for the purpose ``label``."""
    return derive_rng(key, label).permutation(n)


def derive_initial_state(key: bytes, label: str, x0: np.ndarray, low: np.ndarray,
                         high: np.ndarray, spread: float) -> tuple[np.ndarray, float]:
    """Key-derived initial state near ``x0`` and a burn-in fraction in [0, 1).

    Parameters
    ----------
    x0 : ndarray, shape (dim,)
        A public state in the basin of the attractor.
    low, high : ndarray, shape (dim,)
        The attractor's range per state; the offset is ``spread * (u - 0.5) * (high - low)``
        with ``u`` uniform in [0, 1) from the key, so it stays within a safe range.
    spread
        Fraction of the range, in [0, 1].

    Returns
    -------
    state : ndarray, shape (dim,)
    burn_in_fraction : float
        Uniform in [0, 1); the caller scales it to its largest burn-in.
    """
    x0 = np.asarray(x0, dtype=float)
    u = derive_uniform(key, label, x0.size + 1)
    state = x0 + spread * (u[:-1] - 0.5) * (np.asarray(high) - np.asarray(low))
    return state, float(u[-1])


def derive_thresholds(key: bytes, label: str, thresholds: np.ndarray, jitter: float,
                      low: float, high: float) -> np.ndarray:
    """Shift increasing ``thresholds`` by key-derived amounts that keep them safe.

    Each threshold moves by at most ``jitter`` (< 0.5) times the gap to its neighbour on that
    side; the outermost ones use the distance to ``low`` / ``high`` (the range of the switching
    signal) as their outer gap. So the thresholds stay strictly increasing, every mode keeps an
    interval of the signal's range, and no threshold leaves the range.

    Returns
    -------
    ndarray, shape like ``thresholds``
    """
    th = np.asarray(thresholds, dtype=float)
    if not 0.0 <= jitter < 0.5:
        raise ValueError(f'jitter must be in [0, 0.5), got {jitter!r}')
    if th.size == 0 or jitter == 0.0:
        return th.copy()
    edges = np.concatenate([[min(low, th[0])], th, [max(high, th[-1])]])
    below = th - edges[:-2]
    above = edges[2:] - th
    u = derive_uniform(key, label, th.size) * 2.0 - 1.0
    return th + jitter * np.where(u < 0, u * below, u * above)
