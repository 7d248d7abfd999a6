"""``robot_emulator``: the emulated robot on a pseudo-terminal, to try the bridge on a desk.

Example::

    robot_emulator --link /tmp/robot_tty --link-key-file robot1.link.key
    serial_bridge_node --ros-args -p port:=/tmp/robot_tty -p link_key_file:=robot1.link.key

Without ``--link-key-file`` the emulated MCU holds the public demo link key (what the bridge
uses without ``link_key_file``).

Faults can be injected from the command line (``--bit-error-rate 1e-3``, ``--frame-loss
0.5``, ...) to see how the bridge reports them on ``/diagnostics``.
"""

from __future__ import annotations

import argparse
import sys
import time

from chaos_patrol import keys
from chaos_patrol.config import ConfigError, build
from chaos_patrol.link.emulator import EmulatorConfig, LinkFaults, make_emulator
from chaos_patrol.ranging import RangingConfig


def build_parser() -> argparse.ArgumentParser:
    """Return the command-line parser."""
    ap = argparse.ArgumentParser(prog='robot_emulator', description=__doc__.split('\n')[0])
    ap.add_argument('--link', help='symlink kept pointing at the pty (e.g. /tmp/robot_tty)')
    ap.add_argument('--baud', type=int, default=9600, help='UART baud rate (default 9600)')
    ap.add_argument('--link-key-file',
                    help='the link key provisioned in the emulated MCU (chaos_patrol_keygen '
                         '--link); default: the public demo link key')
    ap.add_argument('--pose', type=float, nargs=3, default=(1.0, 1.0, 0.0),
                    metavar=('X', 'Y', 'PHI'), help='initial pose [m, m, rad]')
    ap.add_argument('--area', type=float, nargs=2, default=(10.0, 10.0), metavar=('W', 'H'),
                    help='walls of the patrol rectangle [m] (default 10 10)')
    ap.add_argument('--seed', type=int, default=0, help='random seed (default 0)')
    ap.add_argument('--bit-error-rate', type=float, default=0.0)
    ap.add_argument('--frame-loss', type=float, default=0.0)
    ap.add_argument('--delay', type=float, default=0.0, help='one-way latency [s]')
    ap.add_argument('--garbage', type=float, default=0.0, help='garbage bytes per second')
    ap.add_argument('--host-baud', type=int, default=0,
                    help='pretend the host uses this baud rate (0: read the pty settings)')
    ap.add_argument('--status-period', type=float, default=5.0,
                    help='print counters every N seconds (0: never)')
    ap.add_argument('--duration', type=float, default=0.0,
                    help='exit after this many seconds (0: run until Ctrl-C)')
    return ap


def main(argv=None) -> int:
    """Run the emulator until Ctrl-C; return the exit code."""
    args = build_parser().parse_args(argv)
    try:
        config = build(EmulatorConfig, {'baud': args.baud}, 'emulator')
        faults = build(LinkFaults, {'bit_error_rate': args.bit_error_rate,
                                    'frame_loss': args.frame_loss, 'delay_s': args.delay,
                                    'garbage_bytes_per_s': args.garbage,
                                    'host_baud': args.host_baud}, 'faults')
        ranging = build(RangingConfig, {'area_width_m': args.area[0],
                                        'area_height_m': args.area[1]}, 'ranging')
        link_key = keys.load_key(args.link_key_file) if args.link_key_file else \
            keys.DEMO_LINK_KEY
    except (ConfigError, keys.KeyFileError) as exc:
        print(f'robot_emulator: {exc}', file=sys.stderr)
        return 2
    emu = make_emulator(ranging_config=ranging, config=config, faults=faults,
                        link_path=args.link, seed=args.seed, pose=tuple(args.pose),
                        link_key=link_key)
    try:
        device = emu.start().device
    except OSError as exc:
        print(f'robot_emulator: cannot create the pty or link: {exc}', file=sys.stderr)
        return 1
    where = f'{device} (link {args.link})' if args.link else device
    print(f'robot_emulator: listening on {where} at {args.baud} baud', flush=True)
    t_start = time.monotonic()
    t_status = t_start
    try:
        while emu.error is None:
            time.sleep(0.1)
            now = time.monotonic()
            if args.duration and now - t_start >= args.duration:
                break
            if args.status_period and now - t_status >= args.status_period:
                t_status = now
                core = emu.core
                x, y, phi = core.sim.pose
                print(f'pose ({x:.3f}, {y:.3f}, {phi:.3f})  enabled={core.enabled}  '
                      f'rx ok/bad {core.rx_ok}/{core.rx_bad}  executed {len(core.executed)}  '
                      f'watchdog trips {len(core.watchdog_trips)}  '
                      f'bytes out {emu.stats.bytes_to_host}', flush=True)
    except KeyboardInterrupt:
        pass
    finally:
        emu.stop()
    if emu.error is not None:
        print(f'robot_emulator: stopped by an error: {emu.error!r}', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
