"""A man-in-the-middle between serial_bridge_node and the robot: the attacker of the tests.

:class:`MitmProxy` opens the emulated robot's pty like a host would and offers its own pty
(behind a symlink) to the bridge, then relays whole frames (bytes up to a 0x00) both ways,
like the transparent radio dongle, while it records every frame with its time and direction.
The attacks are its methods: inject any bytes at any time in either direction, hold (stall)
and release (burst) a direction, flip bits, drop everything, and unplug/replug the bridge's
side. It knows nothing of the keys: it is the adversary of docs/protocol.md section 0.
"""

from __future__ import annotations

import errno
import os
import pty
import select
import termios
import threading
import time
import tty
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np

TO_MCU = 'to_mcu'
TO_HOST = 'to_host'


@dataclass(frozen=True)
class Captured:
    """One frame the proxy relayed (or dropped), with its arrival time."""

    t: float
    direction: str
    frame: bytes


def _raw(fd: int, baud_const=termios.B9600) -> None:
    tty.setraw(fd)
    attrs = termios.tcgetattr(fd)
    attrs[4] = attrs[5] = baud_const
    termios.tcsetattr(fd, termios.TCSANOW, attrs)


class MitmProxy:
    """Relay frames between a robot pty (``robot_path``) and a new pty at ``link_path``.

    Parameters
    ----------
    robot_path
        The emulated robot's port (its symlink).
    link_path
        Where the bridge will find the proxy's port (a symlink, kept while plugged).
    seed
        Seed of the bit-flip generator.
    """

    def __init__(self, robot_path, link_path, seed: int = 0) -> None:
        self.robot_path = str(robot_path)
        self.link_path = Path(link_path)
        self.rng = np.random.default_rng(seed)
        self.captured: list[Captured] = []
        self.ber = 0.0
        self.bits_flipped = 0
        self.drop = {TO_MCU: False, TO_HOST: False}
        self.held = {TO_MCU: None, TO_HOST: None}          # list while holding
        self.error: BaseException | None = None
        self._lock = threading.RLock()
        self._partial = {TO_MCU: bytearray(), TO_HOST: bytearray()}
        self._inject: deque[tuple[str, bytes]] = deque()
        self._robot_fd: int | None = None
        self._master: int | None = None
        self._slave: int | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # ------------------------------------------------------------------ set-up
    def start(self) -> 'MitmProxy':
        """Open the robot's port, create the bridge-side pty and start relaying."""
        self._robot_fd = os.open(self.robot_path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        _raw(self._robot_fd)
        self.plug()
        self._thread = threading.Thread(target=self._run, name='mitm', daemon=True)
        self._thread.start()
        return self

    def plug(self) -> None:
        """Create the bridge-side pty and point the symlink at it (cable plugged in)."""
        with self._lock:
            if self._master is not None:
                return
            master, slave = pty.openpty()
            _raw(slave)
            os.set_blocking(master, False)
            self._master, self._slave = master, slave
            tmp = self.link_path.with_name(self.link_path.name + '.tmp')
            if tmp.is_symlink() or tmp.exists():
                tmp.unlink()
            tmp.symlink_to(os.ttyname(slave))
            os.replace(tmp, self.link_path)
            self._partial[TO_MCU].clear()

    def unplug(self) -> None:
        """Make the bridge's port vanish (the USB cable pulled)."""
        with self._lock:
            if self.link_path.is_symlink():
                self.link_path.unlink()
            for fd in (self._master, self._slave):
                if fd is not None:
                    try:
                        os.close(fd)
                    except OSError:
                        pass
            self._master = self._slave = None

    def stop(self) -> None:
        """Stop relaying and close everything."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.unplug()
        if self._robot_fd is not None:
            os.close(self._robot_fd)
            self._robot_fd = None

    # ------------------------------------------------------------------ attacks
    def inject(self, direction: str, data: bytes) -> None:
        """Send ``data`` (e.g. a captured frame) in ``direction`` as soon as possible."""
        self._inject.append((direction, bytes(data)))

    def hold(self, direction: str) -> None:
        """Stop forwarding ``direction``; keep the frames for :meth:`release`."""
        with self._lock:
            if self.held[direction] is None:
                self.held[direction] = []

    def release(self, direction: str) -> int:
        """Forward everything held in ``direction`` at once (a burst); return the count."""
        with self._lock:
            frames, self.held[direction] = self.held[direction] or [], None
            for f in frames:
                self._inject.append((direction, f))
            return len(frames)

    def frames(self, direction: str, since: float = 0.0, type_byte: int | None = None
               ) -> list[Captured]:
        """Captured well-formed-looking frames of a direction (optionally of one type)."""
        from chaos_patrol.link import protocol as p
        out = []
        for c in list(self.captured):
            if c.direction != direction or c.t < since:
                continue
            if type_byte is not None:
                try:
                    if p.decode_block(c.frame[:-1]).msg_type != type_byte:
                        continue
                except p.ProtocolError:
                    continue
            out.append(c)
        return out

    # ------------------------------------------------------------------ relay
    def _flip(self, frame: bytes) -> bytes:
        if self.ber <= 0.0:
            return frame
        arr = np.frombuffer(frame, dtype=np.uint8).copy()
        flips = self.rng.random((arr.size, 8)) < self.ber
        if flips.any():
            self.bits_flipped += int(flips.sum())
            arr ^= (flips * (1 << np.arange(8))).sum(axis=1).astype(np.uint8)
        return arr.tobytes()

    def _write(self, fd: int | None, data: bytes) -> None:
        if fd is None or not data:
            return
        try:
            os.write(fd, data)
        except BlockingIOError:
            pass
        except OSError as exc:
            if exc.errno not in (errno.EIO, errno.EBADF):
                raise

    def _out_fd(self, direction: str) -> int | None:
        return self._robot_fd if direction == TO_MCU else self._master

    def _relay(self, direction: str, data: bytes) -> None:
        buf = self._partial[direction]
        buf += data
        while True:
            i = buf.find(0)
            if i < 0:
                if len(buf) > 256:                 # garbage without a delimiter: pass it on
                    self._write(self._out_fd(direction), bytes(buf))
                    buf.clear()
                return
            frame = bytes(buf[:i + 1])
            del buf[:i + 1]
            self.captured.append(Captured(time.monotonic(), direction, frame))
            if self.drop[direction]:
                continue
            if self.held[direction] is not None:
                self.held[direction].append(frame)
                continue
            self._write(self._out_fd(direction), self._flip(frame))

    def _read(self, fd: int | None) -> bytes:
        if fd is None:
            return b''
        try:
            return os.read(fd, 4096)
        except BlockingIOError:
            return b''
        except OSError as exc:
            if exc.errno in (errno.EIO, errno.EBADF):
                return b''
            raise

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                with self._lock:
                    while self._inject:
                        direction, data = self._inject.popleft()
                        self._write(self._out_fd(direction), data)
                    self._relay(TO_HOST, self._read(self._robot_fd))
                    self._relay(TO_MCU, self._read(self._master))
                fds = [fd for fd in (self._robot_fd, self._master) if fd is not None]
                try:
                    select.select(fds, [], [], 0.002)
                except (OSError, ValueError):
                    time.sleep(0.002)
        except BaseException as exc:          # surfaced to the tests, never silent
            self.error = exc
            raise
