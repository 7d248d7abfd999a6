"""Which test modules are pure algorithm tests: they import nothing of ROS, even indirectly.

A module is impure if it, or any ``chaos_patrol`` module it imports (at any depth, imports
inside functions included), imports a ROS package (rclpy, a message package, launch,
ament_index_python, tf2_ros). Python 3.12 has no rclpy wheels: ``scripts/dev.sh test`` runs the
pure modules there with ``CHAOS_PATROL_PURE=1`` (see conftest.py).
"""

from __future__ import annotations

import ast
import functools
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

ROS = {'rclpy', 'rcl_interfaces', 'lifecycle_msgs', 'std_msgs', 'std_srvs', 'geometry_msgs',
       'nav_msgs', 'sensor_msgs', 'diagnostic_msgs', 'visualization_msgs', 'builtin_interfaces',
       'launch', 'launch_ros', 'ament_index_python', 'tf2_ros', 'rosidl_runtime_py'}


def _imports(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            if node.level:
                continue
            out.add(node.module)
            out |= {f'{node.module}.{a.name}' for a in node.names}
    return out


def _module_file(name: str) -> Path | None:
    parts = name.split('.')
    for base in (ROOT.joinpath(*parts).with_suffix('.py'), ROOT.joinpath(*parts, '__init__.py'),
                 ROOT / 'test' / f'{name}.py'):
        if base.is_file():
            return base
    return None


@functools.lru_cache(maxsize=None)
def ros_imports(path: Path) -> frozenset[str]:
    """ROS packages that ``path`` reaches through its imports."""
    found: set[str] = set()
    seen: set[Path] = set()
    todo = [path]
    while todo:
        p = todo.pop()
        if p in seen:
            continue
        seen.add(p)
        for name in _imports(p):
            top = name.split('.')[0]
            if top in ROS:
                found.add(top)
            elif top == 'chaos_patrol' or _module_file(name) is not None:
                target = _module_file(name)
                if target is not None:
                    todo.append(target)
    return frozenset(found)


def is_pure(path: Path) -> bool:
    """True if the test module reaches no ROS package (and does not say ``NEEDS_ROS = True``,
    as one that runs colcon does)."""
    path = Path(path).resolve()
    needs = any(isinstance(n, ast.Assign) and any(getattr(t, 'id', '') == 'NEEDS_ROS'
                                                  for t in n.targets)
                for n in ast.parse(path.read_text()).body)
    return not needs and not ros_imports(path)
