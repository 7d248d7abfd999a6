"""patrol_sim: the whole simulated patrol without the ``ros2`` CLI, and its report.

Starts ``reference_node``, ``controller_node`` and ``sim_base_node`` as processes on their own
ROS domain, records what they publish from an in-process node, stops them, and writes a report
(``run.csv``, ``path.png``, ``switching.png``, ``tracking_error.png``, ``commands.png``,
``summary.json``) and prints the tracking RMSE::

    patrol_sim --duration 60 --out report
    patrol_sim --duration 0          # just run the graph until Ctrl-C (no report)
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from chaos_patrol.bringup import SIM_NODES, NodeProcesses, config_dir, free_domain_id

SETTLE_S = 10.0


class Recorder:
    """An in-process node that records the patrol's topics (ground truth, reference, ...)."""

    def __init__(self, namespace: str = '', domain_id: int = 0):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PointStamped, TwistStamped
        from nav_msgs.msg import Odometry
        from std_msgs.msg import Float64, Int32

        from chaos_patrol.nodes.common import quaternion_to_yaw, stamp_to_s

        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        ns = f'/{namespace.strip("/")}' if namespace.strip('/') else ''
        self.node = rclpy.create_node('patrol_recorder', context=self.context, namespace=ns)
        from rclpy.executors import SingleThreadedExecutor
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.data: dict[str, list] = {k: [] for k in
                                      ('truth', 'odom', 'reference', 'mode', 'cmd', 'switching')}
        self.diagnostics: dict[str, tuple[int, str]] = {}

        def now():
            return self.node.get_clock().now().nanoseconds * 1e-9

        def odom_cb(key):
            def cb(m):
                p = m.pose.pose
                self.data[key].append((stamp_to_s(m.header.stamp), p.position.x, p.position.y,
                                       quaternion_to_yaw(p.orientation)))
            return cb

        def diag_cb(m):
            for s in m.status:
                self.diagnostics[s.name] = (int.from_bytes(s.level, 'little')
                                            if isinstance(s.level, bytes) else int(s.level),
                                            s.message)

        sub = self.node.create_subscription
        sub(Odometry, 'ground_truth', odom_cb('truth'), 50)
        sub(Odometry, 'odom', odom_cb('odom'), 50)
        sub(PointStamped, 'reference/point',
            lambda m: self.data['reference'].append((stamp_to_s(m.header.stamp), m.point.x,
                                                     m.point.y)), 50)
        sub(Int32, 'reference/mode', lambda m: self.data['mode'].append((now(), m.data)), 50)
        sub(Float64, 'reference/switching_signal',
            lambda m: self.data['switching'].append((now(), m.data)), 50)
        sub(TwistStamped, 'cmd_vel',
            lambda m: self.data['cmd'].append((stamp_to_s(m.header.stamp), m.twist.linear.x,
                                               m.twist.angular.z)), 50)
        sub(DiagnosticArray, '/diagnostics', diag_cb, 50)

    def now(self) -> float:
        """Recorder clock [s]."""
        return self.node.get_clock().now().nanoseconds * 1e-9

    def current_error(self) -> float:
        """Distance between the latest ground truth and reference point [m] (inf before)."""
        if not self.data['truth'] or not self.data['reference']:
            return float('inf')
        truth, ref = self.data['truth'][-1], self.data['reference'][-1]
        return float(np.hypot(truth[1] - ref[1], truth[2] - ref[2]))

    def spin_for(self, seconds: float) -> None:
        """Process callbacks for ``seconds``."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.05, max(0.0, end - time.monotonic())))

    def spin_until(self, predicate, timeout: float) -> bool:
        """Spin until ``predicate()`` is true or ``timeout`` passes; return the predicate."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.05)
        return bool(predicate())

    def series(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Recorded topics as (times, values) arrays, sorted by time."""
        out = {}
        for key, rows in self.data.items():
            if not rows:
                out[key] = (np.empty(0), np.empty((0, 3)))
                continue
            arr = np.array(rows, dtype=float)
            arr = arr[np.argsort(arr[:, 0], kind='stable')]
            out[key] = (arr[:, 0], arr[:, 1:])
        return out

    def close(self) -> None:
        """Destroy the node and its context."""
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()


def parse_args(argv=None) -> argparse.Namespace:
    """Command-line options."""
    p = argparse.ArgumentParser(prog='patrol_sim', description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--duration', type=float, default=60.0,
                   help='seconds to record (0 = run until Ctrl-C, no report); default 60')
    p.add_argument('--params', action='append', default=None,
                   help='ROS parameter file(s); default: config/sim.yaml and '
                        'config/sim_office.yaml of the package (the office map)')
    p.add_argument('--out', default='report', help='report folder (default: report)')
    p.add_argument('--namespace', default='', help='run the graph under this namespace')
    p.add_argument('--domain-id', type=int, default=None,
                   help='ROS_DOMAIN_ID (default: derived from the process id)')
    p.add_argument('--controller', default=None,
                   help='override controller_node control.controller')
    p.add_argument('--key-file', default=None, help='override reference_node key_file')
    p.add_argument('--settle', type=float, default=SETTLE_S,
                   help=f'seconds excluded from the steady-state RMSE (default {SETTLE_S:g})')
    args = p.parse_args(argv)
    if args.duration < 0 or not math.isfinite(args.duration):
        p.error(f'--duration: expected a number >= 0, got {args.duration}')
    return args


def main(argv=None) -> int:
    """Run the simulated patrol and write its report."""
    args = parse_args(argv)
    params = args.params or [str(config_dir() / 'sim.yaml'),
                             str(config_dir() / 'sim_office.yaml')]
    for path in params:
        if not Path(path).is_file():
            print(f'patrol_sim: parameter file {path} not found', file=sys.stderr)
            return 2
    domain = args.domain_id if args.domain_id is not None else free_domain_id()
    overrides = {'reference_node': ['publish_switching_signal:=true']}
    if args.controller:
        overrides['controller_node'] = [f'control.controller:={args.controller}']
    if args.key_file:
        overrides['reference_node'].append(f'key_file:={args.key_file}')
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    procs = NodeProcesses(SIM_NODES, params, domain, args.namespace, overrides,
                          log_dir=out / 'logs' if args.duration > 0 else None)
    print(f'patrol_sim: starting {", ".join(SIM_NODES)} on ROS_DOMAIN_ID={domain}',
          file=sys.stderr)
    procs.start()
    recorder = None
    try:
        if args.duration == 0:
            while not procs.exited():
                time.sleep(0.5)
            print(f'patrol_sim: a node exited: {procs.exited()}', file=sys.stderr)
            return 1
        recorder = Recorder(args.namespace, domain)
        ok = recorder.spin_until(lambda: len(recorder.data['truth']) > 0 and
                                 len(recorder.data['reference']) > 0 or procs.exited(), 60.0)
        if procs.exited() or not ok:
            print(f'patrol_sim: the graph did not come up (exited: {procs.exited()}); '
                  f'see {out / "logs"}', file=sys.stderr)
            return 1
        t_start = recorder.now()
        print(f'patrol_sim: recording {args.duration:g} s', file=sys.stderr)
        step = 5.0
        while recorder.now() - t_start < args.duration:
            recorder.spin_for(min(step, args.duration - (recorder.now() - t_start)))
            el = recorder.now() - t_start
            print(f'  {el:5.0f} / {args.duration:g} s', file=sys.stderr, flush=True)
            if procs.exited():
                print(f'patrol_sim: a node exited early: {procs.exited()}', file=sys.stderr)
                return 1
        t_end = recorder.now()
        return write_report(out, recorder, t_start, t_end, args.settle, params,
                            args.namespace)
    except KeyboardInterrupt:
        return 130
    finally:
        procs.stop()
        if recorder is not None:
            recorder.close()


def write_report(out: Path, recorder: Recorder, t_start: float, t_end: float,
                 settle_s: float, params: list[str], namespace: str = '') -> int:
    """Write CSV, plots and summary; print the RMSE."""
    from chaos_patrol import report
    from chaos_patrol.config import load_yaml, ros_section

    data = report.resample(recorder.series(), t_start, t_end, 0.02)
    report.write_csv(out / 'run.csv', data)
    from chaos_patrol.config import merge
    ref_params: dict = {}
    for path in params:
        section = ros_section(load_yaml(path), 'reference_node', namespace or '/')
        ref_params = merge(ref_params, section.get('reference', {}))
    area = (ref_params.get('area_width_m', 10.0), ref_params.get('area_height_m', 10.0))
    grid = None
    map_file = ref_params.get('map', {}).get('yaml_file', '') \
        if ref_params.get('guidance') == 'mapped' else ''
    if map_file:
        from chaos_patrol.maps import load_map
        grid = load_map(map_file)
    plots = report.write_plots(out, data, area, settle_s, grid=grid)
    steady = data['t'] >= settle_s
    summary = {
        'duration_s': float(t_end - t_start),
        'rmse_m': report.rmse(data['error']),
        'steady_rmse_m': report.rmse(data['error'][steady]),
        'steady_max_error_m': float(np.nanmax(data['error'][steady])) if steady.any()
        else float('nan'),
        'settle_s': settle_s,
        'modes_visited': sorted({int(m) for m in data['mode'] if np.isfinite(m)}),
        'diagnostics': {k: {'level': v[0], 'message': v[1]}
                        for k, v in recorder.diagnostics.items()},
        'files': ['run.csv'] + [p.name for p in plots],
    }
    (out / 'summary.json').write_text(json.dumps(summary, indent=2) + '\n')
    print(f'patrol_sim: report in {out}/ ({", ".join(summary["files"])})')
    print(f'tracking RMSE: {summary["rmse_m"]:.4f} m over {summary["duration_s"]:.1f} s; '
          f'steady state (t >= {settle_s:g} s): RMSE {summary["steady_rmse_m"]:.4f} m, '
          f'max {summary["steady_max_error_m"]:.4f} m')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
