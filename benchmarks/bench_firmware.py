"""Firmware figures per image: flash and RAM, worst-case ISR time, CPU load, step jitter.

    scripts/dev.sh python benchmarks/bench_firmware.py

* Flash and RAM: avr-size of firmware/build/<image>.elf (built here with make) against the
  target of < 50 % of the MCU's flash and RAM. RAM is .data + .bss (static: the firmware
  allocates nothing); the stack comes on top, its worst case is the deepest main-loop call
  chain plus one interrupt frame.
* Worst-case ISR time: COUNTED FROM THE DISASSEMBLY (avr-objdump), not measured: the longest
  path through each interrupt handler, with the instruction timings of the AVR instruction
  set manual for the MCU's core (3-byte PC on the ATmega2560: call 5, ret/reti 5), plus the
  interrupt response (5 or 4 cycles) and the vector's jmp (3). Handlers are straight-line code
  with forward branches only (the script refuses a loop it cannot bound).
* CPU load of the interrupts at the worst case: every ISR at its highest rate (both step
  channels at the hard maximum step rate, the UART full in both directions, the 1 kHz clock).
* Step-pulse jitter at the maximum step rate (target < 20 us): from the design (the STEP edges
  are made by the timer's compare units, so an edge moves only if its handler misses the
  next compare, STEP_MIN_DELTA later); measured on the simulated ATmega2560 when the simavr
  harness (firmware/sim) is there, labelled accordingly.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
FW = ROOT / 'firmware'
BUILD = FW / 'build'
F_CPU = 16_000_000
BAUD_BYTES = 960                      # 9600 8N1
MCUS = {'atmega2560': {'flash': 256 * 1024, 'ram': 8 * 1024, 'pc3': True},
        'atmega328p': {'flash': 32 * 1024, 'ram': 2 * 1024, 'pc3': False}}
IMAGES = {'dongle': 'atmega328p', 'base': 'atmega2560', 'base_usb': 'atmega2560'}


def _define(header: str, name: str) -> int:
    text = (FW / 'core' / header).read_text()
    return int(re.search(rf'#define {name} (\d+)', text).group(1))


STEP_RATE_MAX = _define('stepper.h', 'STEP_RATE_HARD_MAX')
STEP_MIN_DELTA = _define('stepper.h', 'STEP_MIN_DELTA')
STEP_TICK_HZ = 2_000_000

ONE = {'add', 'adc', 'sub', 'subi', 'sbc', 'sbci', 'and', 'andi', 'or', 'ori', 'eor', 'com',
       'neg', 'inc', 'dec', 'tst', 'clr', 'ser', 'cp', 'cpc', 'cpi', 'mov', 'movw', 'ldi',
       'in', 'out', 'lsl', 'lsr', 'rol', 'ror', 'asr', 'swap', 'bst', 'bld', 'nop', 'sec',
       'clc', 'sen', 'cln', 'sez', 'clz', 'sei', 'cli', 'ses', 'cls', 'sev', 'clv', 'set',
       'clt', 'seh', 'clh', 'sbr', 'cbr', 'bset', 'bclr', 'wdr', 'sleep'}
TWO = {'adiw', 'sbiw', 'mul', 'muls', 'mulsu', 'fmul', 'fmuls', 'fmulsu', 'ld', 'ldd', 'st',
       'std', 'lds', 'sts', 'push', 'pop', 'sbi', 'cbi', 'rjmp', 'ijmp', 'eijmp'}
THREE = {'jmp', 'lpm', 'elpm', 'spm'}
SKIPS = {'sbrc', 'sbrs', 'sbic', 'sbis', 'cpse'}


def build() -> None:
    if shutil.which('avr-gcc') is None:
        sys.exit('bench_firmware: avr-gcc is missing: sudo apt-get install gcc-avr avr-libc '
                 'simavr libsimavr-dev avrdude')
    subprocess.run(['make', '-s', '-C', str(FW)], check=True)


def sizes(elf: Path) -> tuple[int, int]:
    """(flash, static RAM) bytes from avr-size (SysV format)."""
    out = subprocess.run(['avr-size', '-A', str(elf)], capture_output=True, text=True,
                         check=True).stdout
    sec = {}
    for line in out.splitlines():
        f = line.split()
        if len(f) >= 2 and f[0].startswith('.') and f[1].isdigit():
            sec[f[0]] = int(f[1])
    flash = sec.get('.text', 0) + sec.get('.data', 0)
    ram = sec.get('.data', 0) + sec.get('.bss', 0) + sec.get('.noinit', 0)
    return flash, ram


class Disassembly:
    """Instructions of an .elf and the longest cycle path through its functions."""

    LINE = re.compile(r'^\s*([0-9a-f]+):\s+((?:[0-9a-f]{2} )+)\s*(\S+)\s*([^;]*)(?:;\s*(.*))?$')

    def __init__(self, elf: Path, pc3: bool):
        self.pc3 = pc3
        out = subprocess.run(['avr-objdump', '-d', str(elf)], capture_output=True, text=True,
                             check=True).stdout
        self.ins: dict[int, tuple[str, str, str, int]] = {}
        self.symbols: dict[str, int] = {}
        for line in out.splitlines():
            m = re.match(r'^([0-9a-f]+) <([^>]+)>:$', line)
            if m:
                self.symbols[m.group(2)] = int(m.group(1), 16)
                continue
            m = self.LINE.match(line)
            if m:
                addr = int(m.group(1), 16)
                size = len(m.group(2).split())
                self.ins[addr] = (m.group(3), m.group(4).strip(), m.group(5) or '', size)

    def cost(self, mnemonic: str) -> int:
        if mnemonic in ONE:
            return 1
        if mnemonic in TWO:
            return 2
        if mnemonic in THREE:
            return 3
        if mnemonic in ('call',):
            return 5 if self.pc3 else 4
        if mnemonic in ('rcall', 'icall', 'eicall'):
            return 4 if self.pc3 else 3
        if mnemonic in ('ret', 'reti'):
            return 5 if self.pc3 else 4
        raise ValueError(f'no cycle count for {mnemonic}')

    @staticmethod
    def _target(comment: str) -> int:
        m = re.match(r'0x([0-9a-f]+)', comment)
        if not m:
            raise ValueError(f'branch without a target: {comment!r}')
        return int(m.group(1), 16)

    def longest(self, name: str) -> int:
        """Cycles of the longest path from the start of `name` to its ret/reti."""
        self._done: dict[int, int] = getattr(self, '_done', {})
        return self._walk(self.symbols[name], set())

    def _walk(self, addr: int, visiting: set) -> int:
        # the code is a DAG (forward branches only): the longest path from an address does
        # not depend on how we got there, so it is computed once
        if addr in self._done:
            return self._done[addr]
        if addr in visiting:
            raise ValueError(f'loop at 0x{addr:x}: not bounded by this analysis')
        visiting.add(addr)
        mn, _, comment, size = self.ins[addr]
        nxt = addr + size                   # size in bytes
        if mn in ('ret', 'reti'):
            c = self.cost(mn)
        elif mn in ('rjmp', 'jmp'):
            c = self.cost(mn) + self._walk(self._target(comment), visiting)
        elif mn in ('call', 'rcall'):
            c = self.cost(mn) + self._walk(self._target(comment), set()) + \
                self._walk(nxt, visiting)
        elif mn.startswith('br'):
            c = max(1 + self._walk(nxt, visiting),
                    2 + self._walk(self._target(comment), visiting))
        elif mn in SKIPS:
            skipped = self.ins[nxt][3]          # skipping a 1- or 2-word instruction
            c = max(1 + self._walk(nxt, visiting),
                    1 + skipped // 2 + self._walk(nxt + skipped, visiting))
        else:
            c = self.cost(mn) + self._walk(nxt, visiting)
        visiting.discard(addr)
        self._done[addr] = c
        return c


def vector_names(mcu: str) -> dict[int, str]:
    """Vector number -> name, from the avr-libc headers as avr-gcc sees them."""
    out = subprocess.run(['avr-gcc', f'-mmcu={mcu}', '-dM', '-E', '-x', 'c', '-'],
                         input='#include <avr/io.h>\n', capture_output=True, text=True,
                         check=True).stdout
    names = {}
    for m in re.finditer(r'#define (\w+)_vect_num (\d+)', out):
        names.setdefault(int(m.group(2)), m.group(1))
    return names


def isr_rates(name: str) -> float:
    """Highest rate of each handler [1/s] at the worst case of the firmware."""
    if name.startswith('TIMER1_COMP'):
        return 2.0 * STEP_RATE_MAX            # one match per edge at the hard maximum
    if name.startswith('TIMER0_COMP'):
        return 1000.0
    if name.startswith('USART'):
        return float(BAUD_BYTES)
    return 0.0


def _harness():
    """The simavr harness of firmware/sim (the SIMAVR engineer's), or None if not there."""
    try:
        sys.path.insert(0, str(ROOT))
        from firmware.sim import client
    except ImportError:
        return None
    if client.tools_missing():
        return None
    return client


def measure_costs(client) -> dict[str, int]:
    """Cycles of the main loop's work (firmware/test/avr_cost.c under simavr)."""
    import os
    import time
    import tty
    subprocess.run(['make', '-s', '-C', str(FW), 'cost'], check=True)
    with client.Harness(BUILD / 'avr_cost.elf', speed=0.0) as sim:
        fd = os.open(sim.port, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        tty.setraw(fd)
        buf, t0 = b'', time.monotonic()
        while b'\n' not in buf and time.monotonic() - t0 < 120:
            try:
                buf += os.read(fd, 256)
            except BlockingIOError:
                time.sleep(0.01)
        os.close(fd)
    line = buf.split(b'\n')[0].decode()
    return {k: int(v) for k, v in (f.split('=') for f in line.split())}


def grid_jitter(t: np.ndarray) -> tuple[float, float, float]:
    """(half period, peak, rms) [s] of rising STEP edges against the ideal grid t0 + k h.

    Each recorded edge is a compare match of the unit toggling the pin; fitting the times to
    a grid of half periods makes the figure independent of which level an edge left behind
    (simavr 1.6 sometimes fires a compare event twice, which inverts its idea of the level:
    docs/firmware.md §8). Events within 40 us of the previous one are those duplicates and
    are dropped first (no real edge comes closer than STEP_MIN_DELTA)."""
    t = np.sort(t)
    keep = np.concatenate(([True], np.diff(t) > STEP_MIN_DELTA / STEP_TICK_HZ))
    t = t[keep]
    h = np.median(np.diff(t)) / 2          # rising edges: a period apart; the grid is halves
    k = np.round((t - t[0]) / h)
    h, c = np.polyfit(k, t, 1)
    res = t - (c + h * k)
    return h, float(np.max(np.abs(res))), float(np.sqrt(np.mean(res ** 2)))


def measure_jitter(client, rate: int) -> str:
    """Both wheels at `rate` steps/s on the real base_usb image in a real link session."""
    import os
    import time
    import tty
    sys.path.insert(0, str(ROOT))
    from chaos_patrol.link import protocol as p
    from chaos_patrol.link.eeprom import eeprom_bytes, intel_hex
    from chaos_patrol.link.hostlink import HostLink, SessionRequest
    import tempfile
    key = bytes(range(32))
    with tempfile.TemporaryDirectory() as tmp:
        image = Path(tmp) / 'ee.hex'
        image.write_text(intel_hex(eeprom_bytes(key, 77)))
        with client.Harness(BUILD / 'base_usb.elf', eeprom=image) as sim:
            fd = os.open(sim.port, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
            tty.setraw(fd)
            host = HostLink(key, SessionRequest(250, 67, STEP_RATE_MAX, 2000))
            dec = p.StreamDecoder(p.TO_HOST)
            t0 = time.monotonic()
            os.write(fd, b'\x00' + host.hello(0.0))
            last_cmd = last_hb = -1.0
            while time.monotonic() - t0 < 4.0:
                now = time.monotonic() - t0
                try:
                    data = os.read(fd, 256)
                except BlockingIOError:
                    data = b''
                for pk in dec.feed(data):
                    for f in host.receive(pk, now)[0]:
                        os.write(fd, f)
                if host.up and now - last_hb > 0.5:
                    hb = host.heartbeat(now)
                    if hb:
                        os.write(fd, hb)
                        last_hb = now
                if host.up and now - last_cmd > 0.05:
                    c = host.command(1, 1000 * rate, -1000 * rate, now)
                    if c:
                        os.write(fd, c[0])
                        last_cmd = now
                time.sleep(0.004)
            edges = sim.edges()
            os.close(fd)
    if not host.up:
        return 'no session came up: not measured'
    out = []
    for w, name in ((0, 'right'), (1, 'left')):
        e = edges[edges['wheel'] == w]
        t = e['t'][e['t'] > e['t'].max() - 1.5]
        h, peak, rms = grid_jitter(t)
        out.append(f'{name}: {1 / (2 * h):.1f} steps/s, edge jitter peak {peak * 1e6:.2f} us, '
                   f'rms {rms * 1e6:.3f} us over {len(t)} edges')
    return '; '.join(out)


def main() -> None:
    build()
    print('image     MCU         flash [B]      (target < 50 %)    static RAM [B]  '
          '(target < 50 %)')
    for image, mcu in IMAGES.items():
        flash, ram = sizes(BUILD / f'{image}.elf')
        lim = MCUS[mcu]
        ok_flash = 'ok' if flash < lim['flash'] / 2 else 'MISSED'
        ok_ram = 'ok' if ram < lim['ram'] / 2 else 'MISSED'
        print(f'{image:9s} {mcu:11s} {flash:7d} / {lim["flash"]:6d} = '
              f'{100 * flash / lim["flash"]:5.1f} %  {ok_flash}'
              f'      {ram:5d} / {lim["ram"]:5d} = {100 * ram / lim["ram"]:5.1f} %  {ok_ram}')
    print()
    print('worst-case ISR time, counted from the disassembly (longest path + interrupt '
          'response + vector jmp)')
    worst_step_isr = 0
    worst_latency = 0
    for image, mcu in IMAGES.items():
        pc3 = MCUS[mcu]['pc3']
        dis = Disassembly(BUILD / f'{image}.elf', pc3)
        names = vector_names(mcu)
        load = 0.0
        rows = []
        handler_cycles = {}
        for sym in sorted(dis.symbols):
            m = re.fullmatch(r'__vector_(\d+)', sym)
            if not m:
                continue
            vname = names.get(int(m.group(1)), sym)
            cycles = dis.longest(sym) + (5 if pc3 else 4) + 3
            rate = isr_rates(vname)
            handler_cycles[vname] = cycles
            load += rate * cycles / F_CPU
            if vname.startswith('TIMER1_COMP'):
                worst_step_isr = max(worst_step_isr, cycles)
            rows.append(f'  {image:9s} {vname:14s} {cycles:4d} cycles = '
                        f'{cycles / 16:6.2f} us   at {rate:6.0f}/s')
        if image == 'base':
            worst_latency = sum(c for n, c in handler_cycles.items())
        print('\n'.join(rows))
        print(f'  {image:9s} CPU load of all ISRs at their worst case: {100 * load:.1f} %')
    print()
    # Jitter: an edge is made by the compare unit at its compare value. The handler of the
    # previous match must have written the next compare value before the counter reaches it:
    # latency (the other handlers that can be running, worst case all of them once) plus its
    # own time must stay under STEP_MIN_DELTA.
    budget = STEP_MIN_DELTA * F_CPU // STEP_TICK_HZ
    client = _harness()
    print(f'step-pulse jitter at the maximum rate ({STEP_RATE_MAX} steps/s, target < 20 us):')
    if client is not None:
        print('  MEASURED under simavr (firmware/sim harness, base_usb in a link session): '
              + measure_jitter(client, STEP_RATE_MAX))
    print('  from the design: edges come from the Timer1 compare units, so an edge moves '
          f'only if a handler misses the next compare, {budget} cycles after its match; the '
          f'worst step handler takes {worst_step_isr} cycles and all handlers once '
          f'{worst_latency} cycles; the fractional half '
          f'period moves single edges by 1 timer tick = {1e6 / STEP_TICK_HZ:.1f} us')
    print()
    if client is None:
        print('main-loop costs: the simavr harness (firmware/sim) is not there: not measured')
        return
    cost = measure_costs(client)
    print('main-loop costs, MEASURED under simavr (firmware/test/avr_cost.c, cycles at 16 MHz):')
    for name in ('init', 'aes', 'hello', 'config', 'command', 'heartbeat', 'telemetry',
                 'plan'):
        print(f'  {name:10s} {cost[name]:8d} cycles = {cost[name] / 16000:7.2f} ms')
    per_s = (20 * cost['command'] + 15 * cost['telemetry'] + 2 * cost['heartbeat']
             + 500 * cost['plan'])
    print(f'  CPU load of the main loop at 20 Hz commands, 15 Hz telemetry, 2 Hz heartbeats '
          f'and a ramp in progress: {100 * per_s / F_CPU:.1f} % (+ the ISRs above)')


if __name__ == '__main__':
    main()
