"""Achieved command/telemetry rates and latencies at 9600 baud over the emulated robot.

Runs the bridge's session logic (``BridgeCore`` + ``SerialLink``, no ROS) against the MCU
emulator on a pseudo-terminal throttled to the real baud rate, once with the default rates and
once with rates that saturate the link, and prints what got through.

    scripts/dev.sh python benchmarks/bench_link.py [--seconds 6]
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

import numpy as np

from chaos_patrol.link import protocol as p
from chaos_patrol.link.emulator import EmulatorConfig, make_emulator
from chaos_patrol.link.host import BridgeConfig, BridgeCore, SerialLink


def run(seconds: float, command_hz: float, telemetry_hz: float, baud: int = 9600) -> dict:
    """Drive the emulated robot for ``seconds`` and return the figures."""
    with tempfile.TemporaryDirectory() as tmp:
        link_path = str(Path(tmp) / 'robot_tty')
        emu = make_emulator(config=EmulatorConfig(baud=baud), link_path=link_path, seed=7)
        emu.start()
        config = dataclasses.replace(BridgeConfig(), port=link_path, baud=baud,
                                     command_rate_hz=command_hz,
                                     telemetry_rate_hz=telemetry_hz)
        link = SerialLink(link_path, baud).start()
        core = BridgeCore(config, link)
        rtts, tel_lat, tel_times = [], [], []
        next_cmd = next_poll = next_hb = time.monotonic()
        t_start = time.monotonic()
        t_up = None
        while time.monotonic() - t_start < seconds + 0.5:
            now = time.monotonic()
            if now >= next_poll:
                next_poll += 0.01
                for s in core.poll():
                    tel_times.append(s.t)
                    # MCU time stamp (ms, 16 bit) -> host clock through the emulator's epoch
                    t_mcu = emu.core.t0 + s.mcu_time_ms / 1000.0
                    t_mcu += 65.536 * round((s.t - t_mcu) / 65.536)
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
                if core.rtt_s == core.rtt_s:
                    rtts.append(core.rtt_s)
            time.sleep(0.0005)
        t_end = time.monotonic()
        link.stop()
        emu.stop()
    window = (t_up or t_start) + 0.5, t_end
    span = window[1] - window[0]
    sent = {seq: t for t, seq, _ in core.sent if window[0] <= t <= window[1]}
    lat = []
    executed = 0
    for ex in emu.core.executed:
        t_exec = emu.core.t0 + ex.t
        if window[0] <= t_exec <= window[1] + 0.2 and ex.seq in sent:
            executed += 1
            lat.append(t_exec - sent[ex.seq])
    tel = [t for t in tel_times if window[0] <= t <= window[1]]
    tel_period = np.diff(tel) if len(tel) > 1 else np.array([np.nan])
    return {
        'command_hz': command_hz, 'telemetry_hz': telemetry_hz,
        'commands_sent_per_s': len(sent) / span,
        'commands_executed_per_s': executed / span,
        'command_latency_ms': (1000 * np.median(lat), 1000 * np.max(lat)) if lat else
        (np.nan, np.nan),
        'telemetry_per_s': len(tel) / span,
        'telemetry_jitter_ms': 1000 * float(np.std(tel_period)),
        'telemetry_latency_ms': (1000 * np.median(tel_lat), 1000 * np.max(tel_lat)) if tel_lat
        else (np.nan, np.nan),
        'rtt_ms': (1000 * np.median(rtts), 1000 * np.max(rtts)) if rtts else (np.nan, np.nan),
        'uplink_bytes_per_s': emu.stats.bytes_to_host / (t_end - t_start),
        'downlink_bytes_per_s': emu.stats.bytes_from_host / (t_end - t_start),
        'mcu_tx_overflow_frames': emu.stats.tx_overflow_frames,
        'crc_errors': link.decoder.stats.crc_errors,
    }


def main(argv=None) -> None:
    """Print the figures for the default and a saturating configuration."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--seconds', type=float, default=6.0)
    args = ap.parse_args(argv)
    byte_s = 9600 / 10
    print(f'9600 baud 8N1 = {byte_s:.0f} B/s each way; frames: command '
          f'{p.wire_size(p.Command)} B, telemetry {p.wire_size(p.Telemetry)} B, heartbeat '
          f'{p.wire_size(p.Heartbeat)}/{p.wire_size(p.HeartbeatAck)} B')
    for cmd_hz, tel_hz, label in ((20.0, 15.0, 'defaults'), (40.0, 30.0, 'saturating')):
        r = run(args.seconds, cmd_hz, tel_hz)
        print(f'\n[{label}] command {cmd_hz:.0f} Hz, telemetry {tel_hz:.0f} Hz, '
              f'{args.seconds:.0f} s')
        print(f'  commands: sent {r["commands_sent_per_s"]:.1f}/s, executed by the MCU '
              f'{r["commands_executed_per_s"]:.1f}/s, latency host->MCU median '
              f'{r["command_latency_ms"][0]:.1f} ms, max {r["command_latency_ms"][1]:.1f} ms')
        print(f'  telemetry: received {r["telemetry_per_s"]:.1f}/s, latency MCU->host median '
              f'{r["telemetry_latency_ms"][0]:.1f} ms, max {r["telemetry_latency_ms"][1]:.1f} ms,'
              f' period jitter {r["telemetry_jitter_ms"]:.1f} ms, MCU tx overflow '
              f'{r["mcu_tx_overflow_frames"]} frames')
        print(f'  heartbeat round trip: median {r["rtt_ms"][0]:.1f} ms, max '
              f'{r["rtt_ms"][1]:.1f} ms')
        print(f'  line use: downlink {r["downlink_bytes_per_s"]:.0f} B/s '
              f'({100 * r["downlink_bytes_per_s"] / byte_s:.0f} %), uplink '
              f'{r["uplink_bytes_per_s"]:.0f} B/s ({100 * r["uplink_bytes_per_s"] / byte_s:.0f} %)'
              f', CRC errors {r["crc_errors"]}')


if __name__ == '__main__':
    main()
