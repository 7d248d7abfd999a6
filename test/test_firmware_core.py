"""The firmware's portable core, compiled with the host gcc and checked against Python.

* Step planning (firmware/core/stepper.c, motion.c) runs in firmware/test/host_stepper.c,
  which plays the ATmega2560's Timer1 output-compare units exactly. The edges it produces
  are checked against an independent computation: steady rates within 1 % of the command
  (down to rates whose half period exceeds the 16-bit compare range), ramps within the
  acceleration limit, DIR changes only while STEP is low and well before the next step,
  counters equal to the signed edges, and an immediate stop.
* Sensor readings -> telemetry fields (core/sensors.c) against the same arithmetic in Python.
* Frame assembly of the dongle (core/frame.c) against the rules of docs/firmware.md.
* The AVR images themselves build with avr-gcc (skipped with a message on a desk without the
  AVR tools, a failure under CI=true).
"""

from __future__ import annotations

import math
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
FW = ROOT / 'firmware'
TICK_HZ = 2_000_000
_HEADER = (FW / 'core' / 'stepper.h').read_text()
MIN_DELTA = int(re.search(r'#define STEP_MIN_DELTA (\d+)u', _HEADER).group(1))    # ticks
PLAN_MS = int(re.search(r'#define STEP_PLAN_MS (\d+)u', _HEADER).group(1))
AVR_TOOLS_HINT = ('the AVR tools are missing: sudo apt-get install gcc-avr avr-libc '
                  'simavr libsimavr-dev avrdude')


def _compile(tmp: Path, name: str, sources: list[str]) -> Path:
    gcc = shutil.which('gcc') or shutil.which('cc')
    if gcc is None:
        pytest.fail('no host C compiler (gcc) to build the firmware core tests')
    exe = tmp / name
    cmd = [gcc, '-std=c99', '-O2', '-Wall', '-Wextra', '-Werror', '-I', str(FW / 'core'),
           '-o', str(exe)] + [str(FW / s) for s in sources]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    return exe


@pytest.fixture(scope='module')
def stepper_exe(tmp_path_factory) -> Path:
    return _compile(tmp_path_factory.mktemp('fw'), 'host_stepper',
                    ['test/host_stepper.c', 'core/stepper.c', 'core/motion.c'])


@pytest.fixture(scope='module')
def core_exe(tmp_path_factory) -> Path:
    return _compile(tmp_path_factory.mktemp('fw'), 'host_core',
                    ['test/host_core.c', 'core/sensors.c', 'core/frame.c'])


class Edges:
    """Parsed output of host_stepper: edge times [s] per wheel."""

    def __init__(self, text: str):
        self.rise = {0: [], 1: []}
        self.rise_dir = {0: [], 1: []}
        self.fall = {0: [], 1: []}
        self.dir_changes = {0: [], 1: []}
        self.count = {}
        for line in text.splitlines():
            f = line.split()
            w = int(f[1])
            if f[0] == 'R':
                self.rise[w].append(int(f[2]) / TICK_HZ)
                self.rise_dir[w].append(int(f[3]))
            elif f[0] == 'F':
                self.fall[w].append(int(f[2]) / TICK_HZ)
            elif f[0] == 'D':
                self.dir_changes[w].append((int(f[2]) / TICK_HZ, int(f[3])))
            elif f[0] == 'C':
                self.count[w] = int(f[2])

    def times(self, w: int) -> np.ndarray:
        return np.array(self.rise[w])

    def rate(self, w: int, t0: float, t1: float) -> float:
        """Mean step rate over the rising edges in [t0, t1] [steps/s]."""
        t = self.times(w)
        t = t[(t >= t0) & (t <= t1)]
        return (len(t) - 1) / (t[-1] - t[0])


def run_stepper(exe: Path, script: list[str]) -> Edges:
    out = subprocess.run([str(exe)], input='\n'.join(script) + '\n', capture_output=True,
                         text=True, check=True, timeout=60).stdout
    return Edges(out)


@pytest.mark.parametrize('rate_sps', [5.0, 12.5, 31.0, 250.0, 1118.907, 3055.0, 4000.0,
                                      -424.413, -2500.0])
def test_steady_rates_within_one_percent(stepper_exe, rate_sps):
    # 5 steps/s: a half period of 200000 ticks, three times the 16-bit compare range
    duration = max(1.0, 40.0 / abs(rate_sps))
    t_end = int(1000 * (0.5 + duration)) + 10
    edges = run_stepper(stepper_exe, [f'0 set 1 {round(1000 * rate_sps)} '
                                      f'{round(-500 * rate_sps)} 2000',
                                      f'{t_end} end'])
    settle = abs(rate_sps) / 20000.0 + 0.01       # the ramp at 20000 steps/s^2
    for w, want in ((0, rate_sps), (1, -rate_sps / 2)):
        got = edges.rate(w, settle + 0.3 / abs(want), t_end / 1000.0)
        assert got == pytest.approx(abs(want), rel=0.01), (w, got, want)
        # direction of every step and the counter sign
        assert set(edges.rise_dir[w]) == {1 if want > 0 else 0}
        assert edges.count[w] == len(edges.rise[w]) * (1 if want > 0 else -1)


def test_steady_rate_is_exact_over_long_windows(stepper_exe):
    # the fractional half period (1/256 tick) makes the mean rate exact, not just 1 %
    edges = run_stepper(stepper_exe, ['0 set 1 3055000 1000000 2000', '3000 end'])
    assert edges.rate(0, 0.5, 3.0) == pytest.approx(3055.0, rel=2e-5)
    assert edges.rate(1, 0.5, 3.0) == pytest.approx(1000.0, rel=2e-5)


def _instant_rates(edges: Edges, w: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rate of each step interval [steps/s, signed], at the interval's midpoint, and its
    length."""
    t = edges.times(w)
    sign = np.where(np.array(edges.rise_dir[w][1:]) == 1, 1.0, -1.0)
    dt = np.diff(t)
    return (t[1:] + t[:-1]) / 2, sign / dt, dt


def _check_accel(t, r, dt, accel: float, window: float = 0.02):
    """For every pair of step intervals at least `window` apart,
    |dr| <= accel * (dt + 2 plan periods + half the longer interval).

    The planner changes the rate every PLAN_MS and the generator takes a new period at its
    next edge (every half period), so a rate is defined to within those two quanta."""
    j = np.searchsorted(t, t + window)
    ok = j < len(t)
    i = np.nonzero(ok)[0]
    j = j[ok]
    dr = np.abs(r[j] - r[i])
    bound = accel * (t[j] - t[i] + 2 * PLAN_MS / 1000.0 + np.maximum(dt[i], dt[j]) / 2)
    worst = np.max(dr - bound)
    assert worst <= 0.0, f'ramp exceeds {accel} steps/s^2 by {worst:.1f} steps/s'


@pytest.mark.parametrize('accel_10', [200, 1019, 2000])
def test_ramp_respects_acceleration_limit(stepper_exe, accel_10):
    accel = 10.0 * accel_10
    edges = run_stepper(stepper_exe, [
        '0 set 1 3000000 -1500000 %d' % accel_10,
        '1200 set 1 -3000000 1500000 %d' % accel_10,     # a reversal through zero
        '2600 set 1 0 0 %d' % accel_10,                   # ramped to 0, still enabled
        '3500 end'])
    for w, top in ((0, 3000.0), (1, 1500.0)):
        t, r, dt = _instant_rates(edges, w)
        _check_accel(t, r, dt, accel)
        # and the ramp is not slower than the limit either: it reaches the rate in time
        t_reach = top / accel
        if t_reach < 1.0:
            reached = t[np.abs(r) >= 0.99 * top]
            assert reached.size and reached[0] <= t_reach + 0.02, (w, reached[:1], t_reach)


def test_stalled_main_loop_never_ramps_faster(stepper_exe):
    # a 60 ms stall in the middle of a ramp (a handshake's key derivation): the rate holds,
    # then continues at the limit; it never jumps to catch up
    edges = run_stepper(stepper_exe, ['0 set 1 3000000 3000000 500', '100 stall 60',
                                      '900 end'])
    t, r, dt = _instant_rates(edges, 0)
    _check_accel(t, r, dt, 5000.0)
    held = r[(t > 0.11) & (t < 0.155)]
    assert held.size and np.ptp(held) < 0.02 * held.mean()


def test_direction_changes_only_between_steps(stepper_exe):
    edges = run_stepper(stepper_exe, ['0 set 1 2000000 -2000000 2000',
                                      '500 set 1 -2000000 2000000 2000',
                                      '1000 set 1 2000000 -2000000 2000', '1500 end'])
    for w in (0, 1):
        rise, fall = edges.times(w), np.array(edges.fall[w])
        assert len(edges.dir_changes[w]) >= 2
        for t_dir, _ in edges.dir_changes[w]:
            # STEP is low: the last edge before the DIR change was a falling one
            last_rise = rise[rise <= t_dir]
            last_fall = fall[fall <= t_dir]
            if last_rise.size:
                assert last_fall.size and last_fall[-1] >= last_rise[-1]
            nxt = rise[rise > t_dir]
            if nxt.size:
                assert nxt[0] - t_dir >= MIN_DELTA / TICK_HZ * 0.999
        # counter = forward steps - backward steps
        d = np.array(edges.rise_dir[w])
        assert edges.count[w] == int(np.sum(d == 1) - np.sum(d == 0))


def test_disable_stops_pulses_at_once(stepper_exe):
    edges = run_stepper(stepper_exe, ['0 set 1 3000000 100000 2000', '700 set 0 0 0 2000',
                                      '1500 end'])
    for w in (0, 1):
        t = edges.times(w)
        # the order reaches the ISR at its next match: at most STEP_CHUNK (2 ms) later
        assert t[-1] <= 0.700 + 0.002 + 1e-9
        # the pin ends low
        assert len(edges.fall[w]) == len(edges.rise[w])


def test_pulse_high_time_is_half_the_period(stepper_exe):
    edges = run_stepper(stepper_exe, ['0 set 1 4000000 4000000 2000', '1000 end'])
    rise, fall = edges.times(0), np.array(edges.fall[0])
    sel = (rise > 0.5) & (rise < 0.99)
    high = fall[np.searchsorted(fall, rise[sel])] - rise[sel]
    assert high.min() >= 249 / TICK_HZ and high.max() <= 251 / TICK_HZ   # 125 us +- 1 tick


# ---------------------------------------------------------------- sensors -> telemetry

def _run_core(exe: Path, lines: list[str]) -> list[list[str]]:
    out = subprocess.run([str(exe)], input='\n'.join(lines) + '\n', capture_output=True,
                         text=True, check=True, timeout=30).stdout
    return [ln.split() for ln in out.splitlines()]


def _gyro_field(raws) -> int:
    """Mean of the raw MPU-6050 readings in units of 200 urad/s, rounded half away from 0."""
    if not raws:
        return 0
    urads = np.mean(raws) * math.pi / 180.0 / 131.0 * 1e6
    q = urads / 200.0
    v = int(math.floor(abs(q) + 0.5)) * (1 if q >= 0 else -1)
    return max(-0x8000, min(0x7FFF, v))


def test_gyro_and_ir_fields_match_python(core_exe):
    rng = np.random.default_rng(9)
    lines, want = [], []
    last = [0] * 8
    t = 0
    for frame in range(40):
        n = int(rng.integers(0, 30))
        base = int(rng.integers(-32768, 32767))
        raws = [int(np.clip(base + rng.integers(-300, 300), -32768, 32767)) for _ in range(n)]
        lines += [f'gyro 0 {r}' for r in raws]
        irs = []
        for ch in range(8):
            k = int(rng.integers(0, 12))
            vals = [int(v) for v in rng.integers(0, 700, k)]
            irs.append(vals)
            for v in vals:
                t += 1
                lines.append(f'ir {ch} {v} {t}')
        lines.append('take')
        ir_want = [int(math.floor(sum(v) / len(v) + 0.5)) if v else last[ch]
                   for ch, v in enumerate(irs)]
        last = [v[-1] if v else last[ch] for ch, v in enumerate(irs)]
        want.append((_gyro_field(raws), ir_want))
    got = [f for f in _run_core(core_exe, lines) if f[0] == 'T']
    assert len(got) == len(want)
    for g, (gyro, ir) in zip(got, want):
        assert int(g[1]) == gyro
        assert [int(v) for v in g[2:10]] == ir


def test_gyro_scale_and_sign(core_exe):
    # 1 rad/s counter-clockwise = 1 / (pi / 180 / 131) raw = 7505.7 LSB -> 5000 x 200 urad/s
    raw = round(1.0 / (math.pi / 180.0 / 131.0))
    got = _run_core(core_exe, [f'gyro 0 {raw}', 'take', f'gyro 0 {-raw}', 'take'])
    assert int(got[0][1]) == pytest.approx(5000, abs=1)
    assert int(got[1][1]) == pytest.approx(-5000, abs=1)


def test_sensor_faults_follow_their_cause(core_exe):
    got = _run_core(core_exe, [
        'gyro 0 5', 'gyro 32 0', 'gyro 32 0', 'take', 'fault',     # 2 failures: not yet
        'gyro 32 0', 'take', 'fault',                              # 3: GYRO, detail 0x20
        'gyro 0 7', 'take', 'fault',                               # a good read: gone
        'ir 3 900 1000', 'ir 3 900 1100', 'take', 'fault',         # high for 100 ms: not yet
        'ir 3 900 1200', 'take', 'fault',                          # 200 ms: IR, sensor 3
        'ir 3 400 1300', 'take', 'fault'])                         # plausible again: gone
    takes = [int(f[-1]) for f in got if f[0] == 'T']
    assert takes == [0, 0x40, 0, 0, 0x80, 0]
    groups, cur = [], set()
    for f in got:
        if f[0] == 'X':
            if f[1] == '0':
                groups.append(cur)
                cur = set()
            else:
                cur.add((int(f[1]), int(f[2])))
    assert groups == [set(), {(4, 32)}, set(), set(), {(5, 3)}, set()]


# ---------------------------------------------------------------- dongle framing

def _python_frames(stream: list[int]) -> tuple[list[bytes], tuple[int, int, int]]:
    """The relay's framing rules of docs/firmware.md, written from the text."""
    frames, buf, skip = [], bytearray(), False
    overlong = holes = 0
    for c in stream:
        if c == -2:
            holes += 0 if skip else 1
            skip, buf = True, bytearray()
            continue
        if skip:
            skip = c != 0
            continue
        if c == 0 and not buf:
            continue
        if c != 0 and len(buf) == 31:
            overlong += 1
            skip, buf = True, bytearray()
            continue
        buf.append(c)
        if c == 0:
            frames.append(bytes(buf))
            buf = bytearray()
    return frames, (len(frames), overlong, holes)


def test_frame_assembly_matches_the_rules(core_exe):
    rng = np.random.default_rng(4)
    stream: list[int] = []
    for _ in range(300):
        kind = rng.random()
        n = int(rng.integers(1, 40))
        body = [int(b) for b in rng.integers(1, 256, n)]
        if kind < 0.1:
            body[int(rng.integers(0, n))] = -2          # a byte lost by the UART
        stream += body + [0] * int(rng.integers(1, 3))
    frames, stats = _python_frames(stream)
    got = _run_core(core_exe, [f'byte {c}' for c in stream] + ['stats'])
    assert [bytes.fromhex(f[1]) for f in got if f[0] == 'M'] == frames
    assert tuple(int(v) for v in got[-1][1:]) == stats
    assert max(len(f) for f in frames) == 32 and stats[1] > 0 and stats[2] > 0


# ---------------------------------------------------------------- the AVR images

def test_images_build_with_avr_gcc(tmp_path):
    if shutil.which('avr-gcc') is None or shutil.which('make') is None:
        if os.environ.get('CI', '').lower() == 'true':
            pytest.fail(AVR_TOOLS_HINT)
        pytest.skip(AVR_TOOLS_HINT)
    subprocess.run(['make', '-s', '-C', str(FW), f'BUILD={tmp_path}'], check=True,
                   capture_output=True, text=True)
    for image in ('dongle', 'base', 'base_usb'):
        assert (tmp_path / f'{image}.elf').stat().st_size > 0
        assert (tmp_path / f'{image}.hex').stat().st_size > 0
