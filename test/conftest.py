"""Shared test set-up: an own ROS domain per test process, localhost-only discovery."""

import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

#: CHAOS_PATROL_SELECT=pure: collect only the pure-algorithm test modules (no ROS anywhere in
#: their imports), as scripts/dev.sh does on Python 3.12, where there is no rclpy, and in
#: parallel on the other two suites; CHAOS_PATROL_SELECT=ros: only the others (the nodes,
#: real time: one at a time). CHAOS_PATROL_PURE=1 is the same as SELECT=pure.
SELECT = os.environ.get('CHAOS_PATROL_SELECT', '')
if os.environ.get('CHAOS_PATROL_PURE') == '1':
    SELECT = 'pure'
if SELECT not in ('', 'pure', 'ros'):
    raise pytest.UsageError(f'CHAOS_PATROL_SELECT: expected pure or ros, got {SELECT!r}')


def pytest_ignore_collect(collection_path, config):
    """In a selected run, skip the test modules of the other kind (ROS or pure)."""
    if SELECT and collection_path.suffix == '.py' and collection_path.name.startswith('test_'):
        from purity import is_pure
        return is_pure(collection_path) != (SELECT == 'pure')
    return None


from chaos_patrol.bringup import free_domain_id  # noqa: E402
from chaos_patrol.control.horizon import load_kernels  # noqa: E402

# numba (optional) compiles the controller's kernels once into its cache, here, before any
# test starts node processes: a cold cache takes 5-15 s, a node's start-up should not pay it
load_kernels()

os.environ['ROS_DOMAIN_ID'] = str(free_domain_id())  # reserved for this test process
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('MPLBACKEND', 'Agg')

try:
    from hypothesis import settings
except ImportError:  # the property tests skip themselves without hypothesis
    settings = None
if settings is not None:
    # CI (CI=true) runs the same examples every time: a property test that finds a case fails
    # on a desk (random examples, saved in .hypothesis/) and never at random on a submission
    settings.register_profile('ci', derandomize=True, database=None, print_blob=True)
    if os.environ.get('CI', '').lower() in ('1', 'true', 'yes'):
        settings.load_profile('ci')


@pytest.fixture
def rclpy_context():
    """An initialised rclpy context of its own, shut down after the test."""
    import rclpy
    context = rclpy.Context()
    rclpy.init(context=context)
    yield context
    context.try_shutdown()


@pytest.fixture(scope='session')
def config_dir() -> Path:
    """The package's config folder in the source tree."""
    return ROOT / 'config'


@pytest.fixture(scope='session')
def colcon_install(tmp_path_factory):
    """A colcon build of the package (once per session); the install space of chaos_patrol."""
    import shutil
    import subprocess
    colcon = shutil.which('colcon') or str(Path(sys.executable).parent / 'colcon')
    if not Path(colcon).exists():
        pytest.fail('colcon is not installed in this environment (see requirements.txt)')
    work = tmp_path_factory.mktemp('ws')
    proc = subprocess.run([colcon, '--log-base', str(work / 'log'), 'build', '--base-paths',
                           str(ROOT), '--build-base', str(work / 'build'), '--install-base',
                           str(work / 'install')], cwd=work, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return work / 'install' / 'chaos_patrol'
