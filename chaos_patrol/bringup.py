"""Bring up the node processes of a patrol without the ``ros2`` CLI or launch.

Used by ``patrol_sim`` (the demo) and the integration tests: each node runs as its own process,
``python -m chaos_patrol.nodes.<node> --ros-args --params-file <file>``, on a chosen
``ROS_DOMAIN_ID`` with discovery limited to this machine.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Sequence

SIM_NODES = ('reference_node', 'controller_node', 'sim_base_node')


def config_dir() -> Path:
    """The package's config folder: the installed share/ copy, else the source tree's."""
    try:
        from ament_index_python.packages import (PackageNotFoundError,
                                                 get_package_share_directory)
        try:
            shared = Path(get_package_share_directory('chaos_patrol')) / 'config'
            if shared.is_dir():
                return shared
        except (PackageNotFoundError, OSError, ValueError):
            pass  # not installed through colcon/ament: use the source tree
    except ImportError:
        pass
    return Path(__file__).resolve().parent.parent / 'config'


def ros_env(domain_id: int, base: dict | None = None) -> dict:
    """Environment for node processes: own domain, localhost discovery, unbuffered output."""
    env = dict(os.environ if base is None else base)
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['PYTHONUNBUFFERED'] = '1'
    env.setdefault('OPENBLAS_NUM_THREADS', '1')  # small arrays: threads only add latency
    root = str(Path(__file__).resolve().parent.parent)
    env['PYTHONPATH'] = root + (os.pathsep + env['PYTHONPATH'] if env.get('PYTHONPATH') else '')
    return env


def free_domain_id() -> int:
    """A domain id for this process (1..100), spread by pid so parallel runs differ."""
    return 1 + os.getpid() % 100


class NodeProcesses:
    """Start, watch and stop a set of node processes.

    Parameters
    ----------
    nodes
        Node module names under ``chaos_patrol.nodes``.
    params_files
        Parameter files passed to every node.
    domain_id
        ROS_DOMAIN_ID of the processes.
    namespace
        Optional namespace (e.g. ``robot1``) for the whole graph.
    overrides
        Per node, extra ``name:=value`` parameter overrides. They are written to a parameter
        file of their own, keyed by the node's fully qualified name and passed after the
        others: rcl stores ``-p name:=value`` under ``/**``, which a file's own
        ``/**/node_name`` block overrides, so ``-p`` cannot override a value the file sets.
    log_dir
        Where each node's stdout/stderr go (``<node>.log``, truncated at the first start of
        this object, so a report's logs belong to its run); default: inherit.
    """

    def __init__(self, nodes: Sequence[str], params_files: Sequence[str | Path],
                 domain_id: int, namespace: str = '',
                 overrides: dict[str, Sequence[str]] | None = None,
                 log_dir: str | Path | None = None):
        self.nodes = list(nodes)
        self.params_files = [str(p) for p in params_files]
        self.domain_id = domain_id
        self.namespace = namespace.strip('/')
        self.overrides = overrides or {}
        self.log_dir = Path(log_dir) if log_dir else None
        self.procs: dict[str, subprocess.Popen] = {}
        self._logs: list = []
        self._tmp: Path | None = None

    def fully_qualified_name(self, node: str) -> str:
        """``/namespace/node`` of a node of this graph."""
        return f'/{self.namespace}/{node}' if self.namespace else f'/{node}'

    def command(self, node: str) -> list[str]:
        """The command line that starts ``node``."""
        cmd = [sys.executable, '-m', f'chaos_patrol.nodes.{node}', '--ros-args']
        for p in self.params_files:
            cmd += ['--params-file', p]
        if self.overrides.get(node):
            cmd += ['--params-file', str(self._overrides_file(node))]
        if self.namespace:
            cmd += ['-r', f'__ns:=/{self.namespace}']
        return cmd

    def _overrides_file(self, node: str) -> Path:
        import tempfile

        import yaml

        from chaos_patrol.config import nest
        if self._tmp is None:
            self._tmp = Path(tempfile.mkdtemp(prefix='chaos_patrol_params_'))
        values = {}
        for item in self.overrides[node]:
            name, sep, text = item.partition(':=')
            if not sep:
                raise ValueError(f'override {item!r}: expected name:=value')
            values[name] = yaml.safe_load(text)   # as rcl reads -p values
        path = self._tmp / f'{node}.yaml'
        path.write_text(yaml.safe_dump({self.fully_qualified_name(node): {
            'ros__parameters': nest(values)}}))
        return path

    def start(self, node: str | None = None) -> None:
        """Start one node (or all that are not running)."""
        env = ros_env(self.domain_id)
        for name in [node] if node else self.nodes:
            if name in self.procs and self.procs[name].poll() is None:
                continue
            out = None
            if self.log_dir is not None:
                self.log_dir.mkdir(parents=True, exist_ok=True)
                # one log per run: a restarted node of the same run appends to its own
                mode = 'ab' if name in self.procs else 'wb'
                out = open(self.log_dir / f'{name}.log', mode)
                self._logs.append(out)
            self.procs[name] = subprocess.Popen(self.command(name), env=env, stdout=out,
                                                stderr=subprocess.STDOUT if out else None,
                                                start_new_session=True)

    def stop(self, node: str | None = None, timeout: float = 5.0) -> None:
        """Stop one node (or all) with SIGINT, then SIGKILL after ``timeout``."""
        names = [node] if node else list(self.procs)
        for name in names:
            proc = self.procs.get(name)
            if proc is not None and proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        deadline = time.monotonic() + timeout
        for name in names:
            proc = self.procs.get(name)
            if proc is None:
                continue
            try:
                proc.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        if node is None:
            for f in self._logs:
                f.close()
            self._logs = []
            if self._tmp is not None:
                import shutil
                shutil.rmtree(self._tmp, ignore_errors=True)
                self._tmp = None

    def kill(self, node: str) -> None:
        """Kill a node abruptly (SIGKILL), as a crash would."""
        proc = self.procs[node]
        proc.kill()
        proc.wait()

    def exited(self) -> dict[str, int]:
        """Nodes that have exited, with their return codes."""
        return {n: p.returncode for n, p in self.procs.items() if p.poll() is not None}

    def __enter__(self) -> 'NodeProcesses':
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
