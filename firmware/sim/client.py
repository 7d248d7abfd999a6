"""Python side of cp_simavr, the simavr harness of firmware/sim (see README.md there).

    from firmware.sim.client import Harness, build_harness
    with Harness(base_elf, dongle_elf, speed=1.0) as sim:
        sim.port                     # the pty the serial bridge opens
        sim.set_distances([0.3] * 8)
        sim.steps()

Pure Python and the standard library (numpy for the edge arrays); no rclpy.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np

SIM_DIR = Path(__file__).resolve().parent
ROOT = SIM_DIR.parent.parent
BUILD_DIR = SIM_DIR / 'build'

APT_PACKAGES = ('gcc-avr', 'avr-libc', 'simavr', 'libsimavr-dev', 'avrdude')
INSTALL_HINT = ('the firmware tests need the AVR tools: run scripts/dev.sh as root (or with '
                'sudo) to install them, or: sudo apt-get install ' + ' '.join(APT_PACKAGES)
                + ' make gcc')


def tools_missing() -> list[str]:
    """What of the AVR tool chain and libsimavr is missing on this machine (empty = all there)."""
    missing = [tool for tool in ('avr-gcc', 'make', 'cc') if shutil.which(tool) is None]
    include = None
    if shutil.which('pkg-config'):
        out = subprocess.run(['pkg-config', '--variable=includedir', 'simavr'],
                             capture_output=True, text=True, check=False)
        if out.returncode == 0 and out.stdout.strip():
            include = Path(out.stdout.strip())
    include = include or Path('/usr/include')
    if not (include / 'simavr' / 'sim_avr.h').exists():
        missing.append('libsimavr-dev')
    return missing


def build_harness() -> Path:
    """Builds cp_simavr and its test firmware (make -C firmware/sim); returns the binary."""
    run = subprocess.run(['make', '-s', '-C', str(SIM_DIR)], capture_output=True, text=True,
                         check=False)
    if run.returncode != 0:
        raise RuntimeError('building the simavr harness failed:\n' + run.stdout + run.stderr)
    return BUILD_DIR / 'cp_simavr'


class HarnessError(RuntimeError):
    """The harness refused a command or stopped."""


@dataclass(frozen=True)
class Steps:
    """STEP rising edges counted while the drivers were enabled (EN low), per DIR level."""
    t: float                 # simulated time [s]
    right_forward: int
    right_backward: int
    left_forward: int
    left_backward: int
    right_disabled: int      # edges while EN was high (drivers off): should stay 0
    left_disabled: int

    @property
    def right(self) -> int:
        """Net right-wheel steps (+ forward)."""
        return self.right_forward - self.right_backward

    @property
    def left(self) -> int:
        """Net left-wheel steps (+ forward)."""
        return self.left_forward - self.left_backward


class Harness:
    """One cp_simavr process: a base (and optionally a dongle) AVR running .elf images."""

    def __init__(self, base_elf, dongle_elf=None, *, speed: float = 1.0, seed: int = 1,
                 eeprom=None, eeprom_out=None, link=None, paused: bool = False, binary=None):
        self.binary = Path(binary) if binary else build_harness()
        cmd = [str(self.binary), '--base', str(base_elf), '--speed', repr(float(speed)),
               '--seed', str(int(seed))]
        if dongle_elf is not None:
            cmd += ['--dongle', str(dongle_elf)]
        if eeprom is not None:
            cmd += ['--eeprom', str(eeprom)]
        if eeprom_out is not None:
            cmd += ['--eeprom-out', str(eeprom_out)]
        if link is not None:
            cmd += ['--link', str(link)]
        if paused:                   # resume() once the serial port is open
            cmd += ['--paused']
        self._lock = threading.Lock()
        self.stderr_lines: list[str] = []
        self._proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                      stderr=subprocess.PIPE, text=True, bufsize=1)
        self._stderr_thread = threading.Thread(target=self._drain_stderr, daemon=True)
        self._stderr_thread.start()
        first = self._proc.stdout.readline().split()
        if len(first) != 2 or first[0] != 'ready':
            self._proc.wait(timeout=5)
            raise HarnessError('cp_simavr did not start: ' + ' '.join(first) + '\n'
                               + '\n'.join(self.stderr_lines[-20:]))
        self.port = first[1]
        self.two_boards = dongle_elf is not None

    def _drain_stderr(self):
        for line in self._proc.stderr:
            self.stderr_lines.append(line.rstrip('\n'))

    # -- plumbing -------------------------------------------------------------------------
    def _read(self) -> str:
        line = self._proc.stdout.readline()
        if not line:
            raise HarnessError('cp_simavr stopped: ' + '\n'.join(self.stderr_lines[-20:]))
        if line.startswith('stopped'):
            raise HarnessError('the AVR stopped: ' + '\n'.join(self.stderr_lines[-20:]))
        return line.rstrip('\n')

    def ctl(self, command: str, extra_lines: bool = False):
        """Sends one control line; returns the answer after 'ok' (and the extra lines)."""
        with self._lock:
            self._proc.stdin.write(command + '\n')
            self._proc.stdin.flush()
            answer = self._read()
            if not answer.startswith('ok'):
                raise HarnessError(f'{command!r}: {answer}')
            rest = answer[2:].strip()
            if not extra_lines:
                return rest
            n = int(rest.split()[0])
            return rest, [self._read() for _ in range(n)]

    def close(self):
        """Stops the harness (and writes --eeprom-out)."""
        if self._proc.poll() is None:
            try:
                self.ctl('quit')
            except (HarnessError, BrokenPipeError, OSError):
                pass
            try:
                self._proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
        for stream in (self._proc.stdin, self._proc.stdout):
            if stream:
                stream.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    @property
    def alive(self) -> bool:
        return self._proc.poll() is None

    # -- the world ------------------------------------------------------------------------
    def time(self) -> float:
        """Simulated time [s]."""
        return float(self.ctl('time')) * 1e-9

    def set_distances(self, distances_m) -> None:
        """The 8 Sharp sensors' distances [m] (order of chaos_patrol.ranging.SENSOR_NAMES),
        as their output voltages from chaos_patrol.ranging.sharp_voltage."""
        from chaos_patrol.ranging import sharp_voltage
        d = np.asarray(distances_m, dtype=float)
        if d.shape != (8,):
            raise ValueError('set_distances wants 8 distances')
        self.set_voltages(sharp_voltage(d))

    def set_voltages(self, volts) -> None:
        """The 8 ADC inputs [V] (clipped to 0..5 V, AVCC)."""
        v = [float(x) for x in volts]
        if len(v) != 8:
            raise ValueError('set_voltages wants 8 voltages')
        self.ctl('adc ' + ' '.join(repr(x) for x in v))

    def set_yaw_rate(self, rate_rad_s: float) -> int:
        """The MPU-6050's yaw rate (+ counter-clockwise from above); returns the raw GYRO_ZOUT."""
        return int(self.ctl(f'yaw {float(rate_rad_s)!r}'))

    def set_air(self, loss: float = 0.0, delay_s: float = 0.0) -> None:
        """Radio loss probability per packet and relay delay [s]."""
        self.ctl(f'air {float(loss)!r} {float(delay_s) * 1e3!r}')

    def steps(self) -> Steps:
        t, rf, rb, lf, lb, rd, ld = (int(x) for x in self.ctl('steps').split())
        return Steps(t * 1e-9, rf, rb, lf, lb, rd, ld)

    def pins(self) -> dict:
        return {k: int(v) for k, v in (kv.split('=') for kv in self.ctl('pins').split())}

    def edges(self) -> np.ndarray:
        """STEP rising edges since the last call: structured array t [s], wheel (0 right,
        1 left), dir (1 forward), en (1 drivers enabled)."""
        head, lines = self.ctl('edges', extra_lines=True)
        lost = int(head.split()[1])
        if lost:
            raise HarnessError(f'{lost} edges were lost (read edges more often)')
        out = np.zeros(len(lines), dtype=[('t', 'f8'), ('wheel', 'i1'), ('dir', 'i1'),
                                          ('en', 'i1')])
        if lines:
            raw = np.array([ln.split() for ln in lines], dtype=np.int64)
            out['t'] = raw[:, 0] * 1e-9
            out['wheel'], out['dir'], out['en'] = raw[:, 1], raw[:, 2], raw[:, 3]
        return out

    def airlog(self) -> list[tuple[float, str, bytes]]:
        """Radio payloads on the air since the last call: (t [s], sender, payload)."""
        _, lines = self.ctl('airlog', extra_lines=True)
        out = []
        for ln in lines:
            t, who, *hexes = ln.split()
            out.append((int(t) * 1e-9, who, bytes.fromhex(hexes[0] if hexes else '')))
        return out

    def inject(self, to: str, payload: bytes) -> None:
        """An attacker's radio payload, addressed to what `to` ('base' | 'dongle') listens on."""
        self.ctl(f'inject {to} {bytes(payload).hex()}')

    def stats(self) -> dict:
        out = {}
        for kv in self.ctl('stats').split():
            k, v = kv.split('=')
            out[k] = float(v)
        return out

    def watch(self, address: int, length: int) -> int:
        """Watch `length` bytes of the base's RAM (data address): every change is logged with
        its simulated time (sampled every 100 us). Returns the watch's index."""
        return int(self.ctl(f'watch {int(address)} {int(length)}'))

    def watchlog(self) -> list[tuple[float, int, bytes]]:
        """Changes of the watched RAM since the last call: (t [s], index, new bytes)."""
        head, lines = self.ctl('watchlog', extra_lines=True)
        if int(head.split()[1]):
            raise HarnessError('watch log overflowed (read it more often)')
        out = []
        for ln in lines:
            t, idx, value = ln.split()
            out.append((int(t) * 1e-9, int(idx), bytes.fromhex(value)))
        return out

    def eeprom(self, offset: int = 0, length: int = 64) -> bytes:
        return bytes.fromhex(self.ctl(f'eeprom {int(offset)} {int(length)}'))

    def reset(self, board: str = 'base') -> None:
        """Reboots one AVR (EEPROM and radio chip keep their state)."""
        self.ctl(f'reset {board}')

    def pause(self) -> None:
        self.ctl('pause')

    def resume(self) -> None:
        self.ctl('resume')

    def run_for(self, seconds: float) -> float:
        """While paused: runs `seconds` of simulated time; returns the simulated time."""
        return float(self.ctl(f'run {float(seconds) * 1e9:.0f}')) * 1e-9


def data_symbol(elf, name: str) -> tuple[int, int]:
    """(RAM address, size) of a variable of an AVR .elf (avr-nm; data lives at 0x800000)."""
    out = subprocess.run(['avr-nm', '-S', str(elf)], capture_output=True, text=True, check=True)
    for line in out.stdout.splitlines():
        f = line.split()
        if len(f) == 4 and f[3] == name:
            return int(f[0], 16) - 0x800000, int(f[1], 16)
    raise KeyError(f'{name} is not a sized symbol of {elf}')


def struct_offsets(mcu: str, include_dirs, header: str, struct: str, fields) -> dict[str, int]:
    """offsetof() of `fields` in `struct` as avr-gcc lays it out for `mcu`."""
    src = ['#include <stddef.h>', f'#include "{header}"']
    src += [f'const unsigned short off_{f} = offsetof({struct}, {f});' for f in fields]
    cmd = ['avr-gcc', f'-mmcu={mcu}', '-std=c99', '-Os', '-S', '-o', '-', '-x', 'c', '-']
    cmd += [f'-I{d}' for d in include_dirs]
    out = subprocess.run(cmd, input='\n'.join(src) + '\n', capture_output=True, text=True,
                         check=True).stdout
    offsets, current = {}, None
    for line in out.splitlines():
        line = line.strip()
        if line.startswith('off_') and line.endswith(':'):
            current = line[4:-1]
        elif current and line.startswith('.word'):
            offsets[current] = int(line.split()[1], 0)
            current = None
    missing = set(fields) - set(offsets)
    if missing:
        raise RuntimeError(f'no offsets for {sorted(missing)}')
    return offsets


def step_rate(edges: np.ndarray, wheel: int, t0: float, t1: float) -> float:
    """Signed mean step rate [steps/s] of one wheel over [t0, t1), from its edges."""
    e = edges[(edges['wheel'] == wheel) & (edges['t'] >= t0) & (edges['t'] < t1)
              & (edges['en'] == 1)]
    if len(e) < 2:
        return 0.0
    sign = np.where(e['dir'] == 1, 1.0, -1.0)
    # mean interval over the edges, so that the window's phase does not bias the rate
    return float(np.sum(sign[1:]) / (e['t'][-1] - e['t'][0]))


def step_jitter(edges: np.ndarray, wheel: int) -> dict:
    """Jitter of one wheel's STEP edges at a constant rate: intervals' deviation from their
    mean (peak and RMS) [s]."""
    t = np.sort(edges['t'][edges['wheel'] == wheel])
    if len(t) < 3:
        raise ValueError('need at least 3 edges')
    dt = np.diff(t)
    dev = dt - dt.mean()
    return {'period_s': float(dt.mean()), 'peak_s': float(np.max(np.abs(dev))),
            'rms_s': float(np.sqrt(np.mean(dev ** 2))), 'edges': int(len(t))}


class SimulatedHost:
    """The host's link endpoint (chaos_patrol.link.hostlink.HostLink) on the harness's serial
    port, timed by the SIMULATED clock: the harness is paused and advanced `dt` at a time
    between the host's steps (HELLO until up, commands at 20 Hz, heartbeats at 2 Hz, as the
    bridge does). Nothing then depends on how fast the machine is."""

    def __init__(self, sim: Harness, link_key: bytes, request, dt: float = 0.005):
        import tty
        from chaos_patrol.link import protocol as p
        from chaos_patrol.link.hostlink import HostLink
        self._p, self.sim, self.dt = p, sim, dt
        self.fd = os.open(sim.port, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        tty.setraw(self.fd)
        self.host = HostLink(link_key, request)
        self.decoder = p.StreamDecoder(p.TO_HOST)
        self.rates = None                         # (flags, r, l) [msps] at 20 Hz while up
        self.sent = []                            # (counter, Command)
        self.telemetry = []                       # (simulated t, Telemetry)
        self._hello = self._hb = self._cmd = -float('inf')
        sim.pause()
        self.now = sim.time()

    def run(self, seconds: float) -> None:
        """Advance host and simulation together by `seconds` of simulated time."""
        t_end = self.now + seconds
        while self.now < t_end:
            now = self.now
            try:
                data = os.read(self.fd, 512)
            except BlockingIOError:
                data = b''
            for packet in self.decoder.feed(data):
                replies, msg = self.host.receive(packet, now)
                for frame in replies:
                    os.write(self.fd, frame)
                if isinstance(msg, self._p.Telemetry):
                    self.telemetry.append((now, msg))
            if not self.host.up and now - self._hello > 0.6:
                os.write(self.fd, b'\x00' + self.host.hello(now))
                self._hello = now
            if self.host.up and now - self._hb >= 0.5:
                hb = self.host.heartbeat(now)
                if hb:
                    os.write(self.fd, hb)
                self._hb = now
            if self.host.up and self.rates and now - self._cmd >= 0.05:
                ctr = self.host.tx_counter
                out = self.host.command(*self.rates, now)
                if out:
                    os.write(self.fd, out[0])
                    self.sent.append((ctr, out[1]))
                self._cmd = now
            self.now = self.sim.run_for(self.dt)

    def close(self) -> None:
        os.close(self.fd)


def measure_step_jitter(base_usb_elf, rate: int, accel_10: int = 2000, seconds: float = 1.5,
                        binary=None) -> dict:
    """Both wheels of `base_usb_elf` at `rate` steps/s (right forward, left backward) in a
    real link session on the simulated clock; the STEP edges of the last `seconds` (after a
    1 s ramp) against their mean period. Returns {'right': step_jitter(...), 'left': ...}."""
    import tempfile
    from chaos_patrol.link.eeprom import eeprom_bytes, intel_hex
    from chaos_patrol.link.hostlink import SessionRequest
    key = bytes(range(32))
    with tempfile.TemporaryDirectory() as tmp:
        image = Path(tmp) / 'robot.eeprom.hex'
        image.write_text(intel_hex(eeprom_bytes(key, 77)))
        with Harness(base_usb_elf, eeprom=image, binary=binary) as sim:
            host = SimulatedHost(sim, key, SessionRequest(250, 67, rate, accel_10))
            try:
                host.run(1.5)
                if not host.host.up:
                    raise HarnessError('no link session came up')
                host.rates = (1, 1000 * rate, -1000 * rate)
                host.run(1.0)
                sim.edges()
                host.run(seconds)
                edges = sim.edges()
            finally:
                host.close()
    return {name: step_jitter(edges[edges['en'] == 1], wheel)
            for wheel, name in ((0, 'right'), (1, 'left'))}


def env_ci() -> bool:
    """True under CI (CI=true), where a missing tool is a failure, not a skip."""
    return os.environ.get('CI', '').lower() in ('1', 'true', 'yes')
