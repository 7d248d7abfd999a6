"""The secure link (protocol v2) at 9600 baud: rates, latency, line load, host CPU per frame.

The bridge's own session logic (``BridgeCore`` + ``SerialLink``, no ROS) drives the emulated
robot on a pseudo-terminal that plays the real 9600-baud wire (``PtyEmulator``), at the
default rates and at twice them, and the figures are set against what the wire can carry
(960 B/s each way) and the command period. Then the host's CPU time per frame (encode a
COMMAND, decode a TELEMETRY), and, if avr-gcc and simavr are installed, the AVR cycles of the
crypto (``benchmarks/avr/link_cycles.c`` on an ATmega2560 at 16 MHz). The insecure v1 codec
this replaced is gone; its figures, measured side by side before it went, are in
docs/protocol.md.

    nice -n 19 scripts/dev.sh python benchmarks/bench_link.py [--seconds 6]
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
if str(HERE.parent) not in sys.path:
    sys.path.insert(0, str(HERE.parent))

from chaos_patrol.keys import DEMO_LINK_KEY  # noqa: E402
from chaos_patrol.link import protocol as p  # noqa: E402
from chaos_patrol.link.emulator import make_emulator  # noqa: E402
from chaos_patrol.link.host import BridgeConfig, BridgeCore, SerialLink  # noqa: E402
from chaos_patrol.link.hostlink import HostLink, SessionRequest  # noqa: E402
from chaos_patrol.link.mcu import McuLink, RobotConstants  # noqa: E402

BYTE_S = 960.0


def _stats(values):
    return (1000 * float(np.median(values)), 1000 * float(np.max(values))) if values else \
        (float('nan'), float('nan'))


def run_link(seconds: float, command_hz: float, telemetry_hz: float) -> dict:
    """Drive the emulated robot with protocol v2 for ``seconds``; return the figures."""
    with tempfile.TemporaryDirectory() as tmp:
        link_path = str(Path(tmp) / 'robot_tty')
        emu = make_emulator(link_path=link_path, seed=7).start()
        config = dataclasses.replace(BridgeConfig(), port=link_path, command_rate_hz=command_hz,
                                     telemetry_rate_hz=telemetry_hz)
        link = SerialLink(link_path, 9600).start()
        core = BridgeCore(config, link, DEMO_LINK_KEY)
        tel_times, tel_lat = [], []
        t_start = time.monotonic()
        next_cmd = next_poll = next_hb = t_start
        t_up = None
        cpu0 = time.process_time()
        while time.monotonic() - t_start < seconds + 0.5:
            now = time.monotonic()
            if now >= next_poll:
                next_poll += 0.01
                for s in core.poll():
                    tel_times.append(s.t)
                    t_mcu = emu.core.t0 + s.mcu_time_ms / 1000.0
                    t_mcu += 16777.216 * round((s.t - t_mcu) / 16777.216)
                    tel_lat.append(s.t - t_mcu)
                if core.link_up and t_up is None:
                    t_up = now
            if now >= next_cmd:
                next_cmd += 1.0 / command_hz
                core.on_cmd_vel(0.1, 0.2)
                core.command_tick()
            if now >= next_hb:
                next_hb += 0.5
                core.heartbeat()
            time.sleep(0.0005)
        cpu = time.process_time() - cpu0
        t_end = time.monotonic()
        link.stop()
        emu.stop()
    sent = {(ctr, m.deadline_ms): t for t, ctr, m in core.sent}
    executed = [emu.core.t0 + e.t - sent[(e.counter, e.deadline_ms)]
                for e in emu.core.executed if (e.counter, e.deadline_ms) in sent]
    return _figures(t_start, t_up, t_end, [t for t, _, _ in core.sent], executed, tel_times,
                    tel_lat, core.rtt_history, emu, cpu,
                    {'late': emu.core.link.counters.cmd_late,
                     'auth': core.hostlink.counters.auth_failures})


def _figures(t_start, t_up, t_end, sent_times, exec_delays, tel_times, tel_lat, rtts, emu, cpu,
             extra) -> dict:
    lo = t_up or t_start
    span = t_end - lo
    sent = [t for t in sent_times if t >= lo]
    tel = [t for t in tel_times if t >= lo]
    return {
        'commands_sent_per_s': len(sent) / span,
        'commands_executed_per_s': len(exec_delays) / span,
        'command_latency_ms': _stats([d for d in exec_delays if d < 1.0]),
        'telemetry_per_s': len(tel) / span,
        'telemetry_latency_ms': _stats(tel_lat),
        'rtt_ms': _stats(list(rtts)),
        'uplink_bytes_per_s': emu.stats.bytes_to_host / (t_end - t_start),
        'downlink_bytes_per_s': emu.stats.bytes_from_host / (t_end - t_start),
        'mcu_tx_overflow_frames': emu.stats.tx_overflow_frames,
        'handshake_s': (t_up - t_start) if t_up else float('nan'),
        'host_cpu_percent': 100.0 * cpu / (t_end - t_start),
        **extra,
    }


def codec_cpu(reps: int = 3000) -> dict:
    """Host CPU per frame [us]: seal+frame a COMMAND, deframe+open a TELEMETRY."""
    out = {}
    host = HostLink(DEMO_LINK_KEY, SessionRequest(250, 67, 3000, 1000))
    mcu = McuLink(DEMO_LINK_KEY, 1, RobotConstants())
    to_host = p.StreamDecoder(p.TO_HOST)
    frames = mcu.receive(host.hello(0.0), 1000)
    for pk in to_host.feed(b''.join(frames)):
        replies, _ = host.receive(pk, 0.02)
        for r in replies:
            for pk2 in to_host.feed(b''.join(mcu.receive(r, 1030))):
                host.receive(pk2, 0.05)
    assert host.up
    t = time.perf_counter()
    for i in range(reps):
        host.command(1, 1118907, 424413, 0.06)
    out['command_encode_us'] = 1e6 * (time.perf_counter() - t) / reps
    tels = [mcu.telemetry(2000 + i, i, -i, 3, 0, (500,) * 8)[0] for i in range(reps)]
    t = time.perf_counter()
    for f in tels:
        for pk in to_host.feed(f):
            host.receive(pk, 1.0)
    out['telemetry_decode_us'] = 1e6 * (time.perf_counter() - t) / reps
    assert host.counters.accepted >= reps
    return out


def avr_cycles() -> dict | None:
    """AVR cycles of the link crypto under simavr (None if the tools are missing)."""
    if not (shutil.which('avr-gcc') and shutil.which('simavr')):
        return None
    core = HERE.parent / 'firmware' / 'core'
    with tempfile.TemporaryDirectory() as tmp:
        elf = Path(tmp) / 'link_cycles.elf'
        subprocess.run(['avr-gcc', '-mmcu=atmega2560', '-DF_CPU=16000000UL', '-std=gnu99', '-Os',
                        f'-I{core}', *map(str, sorted(core.glob('*.c'))),
                        str(HERE / 'avr' / 'link_cycles.c'), '-o', str(elf)], check=True)
        size = subprocess.run(['avr-size', str(elf)], capture_output=True, text=True).stdout
        run = subprocess.run(['timeout', '60', 'simavr', '-m', 'atmega2560', '-f', '16000000',
                              str(elf)], capture_output=True, text=True)
    text = re.sub(r'\x1b\[[0-9;]*m', '', run.stdout + run.stderr)
    out = {m.group(1): int(m.group(2)) for m in re.finditer(r'(\w+) (\d+)', text)}
    text_bytes, data_bytes, bss_bytes = map(int, size.splitlines()[1].split()[:3])
    out.update(text_bytes=text_bytes, data_bytes=data_bytes, bss_bytes=bss_bytes)
    return out


def main(argv=None) -> None:
    """Print the figures, each against what the wire or the period allows."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--seconds', type=float, default=6.0)
    args = ap.parse_args(argv)
    kinds = (p.Command, p.Telemetry, p.Heartbeat, p.HeartbeatAck)
    sizes = {m.__name__: p.wire_size(m) for m in kinds}
    print(f'9600 baud 8N1 = {BYTE_S:.0f} B/s each way; wire bytes: command {sizes["Command"]}, '
          f'telemetry {sizes["Telemetry"]}, heartbeat {sizes["Heartbeat"]}+'
          f'{sizes["HeartbeatAck"]} (every frame <= 32 bytes: one NRF24L01 payload)')
    defaults = BridgeConfig()
    for scale, label in ((1.0, 'defaults'), (2.0, 'twice the defaults')):
        cmd_hz, tel_hz = scale * defaults.command_rate_hz, scale * defaults.telemetry_rate_hz
        r = run_link(args.seconds, cmd_hz, tel_hz)
        print(f'\n[{label}] command {cmd_hz:.0f} Hz, telemetry {tel_hz:.0f} Hz, '
              f'{args.seconds:.0f} s; link up after {r["handshake_s"]:.3f} s (4-frame handshake)')
        executed = 100 * r['commands_executed_per_s'] / cmd_hz
        received = 100 * r['telemetry_per_s'] / tel_hz
        print(f'  commands: sent {r["commands_sent_per_s"]:.1f}/s, executed '
              f'{r["commands_executed_per_s"]:.1f}/s ({executed:.0f} % of the rate), latency '
              f'host->MCU median {r["command_latency_ms"][0]:.1f} ms, '
              f'max {r["command_latency_ms"][1]:.1f} ms (deadline {p.DEADLINE_AHEAD_MS} ms), '
              f'late (not executed) {r["late"]}')
        print(f'  telemetry: {r["telemetry_per_s"]:.1f}/s ({received:.0f} % of the rate), '
              f'latency MCU->host median {r["telemetry_latency_ms"][0]:.1f} ms, '
              f'max {r["telemetry_latency_ms"][1]:.1f} ms, MCU tx overflow '
              f'{r["mcu_tx_overflow_frames"]} frames')
        print(f'  heartbeat round trip median {r["rtt_ms"][0]:.1f} ms, max '
              f'{r["rtt_ms"][1]:.1f} ms; line: down {r["downlink_bytes_per_s"]:.0f} B/s '
              f'({100 * r["downlink_bytes_per_s"] / BYTE_S:.0f} % of the wire), up '
              f'{r["uplink_bytes_per_s"]:.0f} B/s '
              f'({100 * r["uplink_bytes_per_s"] / BYTE_S:.0f} %); authentication failures '
              f'{r["auth"]}; host process CPU {r["host_cpu_percent"]:.0f} % (bridge loop + '
              'emulator + wire threads)')
    c = codec_cpu()
    period_us = 1e6 / defaults.command_rate_hz
    share = 100 * (c['command_encode_us'] + c['telemetry_decode_us']) / period_us
    print(f'\nhost CPU per frame: COMMAND encode {c["command_encode_us"]:.1f} us, TELEMETRY '
          f'decode {c["telemetry_decode_us"]:.1f} us ({share:.2f} % of a command period for '
          'one of each)')
    a = avr_cycles()
    if a is None:
        print('\nAVR: avr-gcc or simavr missing (apt-get install gcc-avr avr-libc simavr)')
        return
    ms = 1000.0 / 16e6
    print(f'\nAVR ATmega2560 @ 16 MHz (avr-gcc -Os, simavr): AES block {a["aes128_block"]} '
          f'cycles; CCM seal/open COMMAND {a["ccm_seal_command"]}/{a["ccm_open_command"]} '
          f'cycles ({a["ccm_open_command"] * ms:.2f} ms), TELEMETRY '
          f'{a["ccm_seal_telemetry"]}/{a["ccm_open_telemetry"]} cycles '
          f'({a["ccm_seal_telemetry"] * ms:.2f} ms); HKDF session keys '
          f'{a["hkdf_session_keys"]} ({a["hkdf_session_keys"] * ms:.0f} ms), K_hello at boot '
          f'{a["hkdf_hello_key"]} ({a["hkdf_hello_key"] * ms:.0f} ms); sizeof(link_t) '
          f'{a["sizeof_link_t"]} B; benchmark image text {a["text_bytes"]} B, data '
          f'{a["data_bytes"]} B, bss {a["bss_bytes"]} B')


if __name__ == '__main__':
    main()
