"""scripts/dev.sh: the set-up script of the README commands and CI."""

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def test_dev_sh_never_deletes_a_users_own_venv(tmp_path):
    """Found 9: on a requirements-hash mismatch dev.sh deleted the CHAOS_PATROL_VENV it was
    pointed at (a user's own environment) and built a new one."""
    venv = tmp_path / 'my venv'
    subprocess.run([sys.executable, '-m', 'venv', '--without-pip', str(venv)], check=True)
    mine = venv / 'my-notes.txt'
    mine.write_text('mine\n')
    env = dict(os.environ, CHAOS_PATROL_VENV=str(venv))
    proc = subprocess.run([str(ROOT / 'scripts' / 'dev.sh'), 'python', '-c', 'pass'], env=env,
                          capture_output=True, text=True, timeout=300)
    assert mine.read_text() == 'mine\n', proc.stderr
    assert 'updating' in proc.stderr


def test_the_pure_run_keeps_the_algorithm_tests_and_drops_the_ros_ones():
    """scripts/dev.sh step 3 runs these on Python 3.12, where there is no rclpy."""
    from purity import is_pure
    tests = ROOT / 'test'
    for name in ('test_reference', 'test_chaos', 'test_fpc', 'test_security_metrics',
                 'test_guard', 'test_config', 'test_keys', 'test_evaluation'):
        assert is_pure(tests / f'{name}.py'), name
    for name in ('test_nodes', 'test_package', 'test_integration', 'test_examples'):
        assert not is_pure(tests / f'{name}.py'), name


def test_the_pure_and_the_ros_selections_split_the_suite_without_overlap():
    """dev.sh runs each suite as SELECT=pure (on every core) then SELECT=ros: together they
    are every test module, each exactly once (conftest.pytest_ignore_collect)."""
    script = ('import sys; sys.path[:0] = ["test", "."]; import conftest\n'
              'from pathlib import Path\n'
              'for f in sorted(Path("test").glob("test_*.py")):\n'
              '    print(f.name, conftest.pytest_ignore_collect(f, None))\n')
    kept = {}
    for select in ('pure', 'ros', ''):
        env = {k: v for k, v in os.environ.items() if k != 'CHAOS_PATROL_PURE'}
        env['CHAOS_PATROL_SELECT'] = select
        out = subprocess.run([sys.executable, '-c', script], cwd=ROOT, env=env,
                             capture_output=True, text=True, timeout=120,
                             check=True).stdout.split('\n')
        rows = [line.split() for line in out if line]
        kept[select] = {name for name, ignored in rows if ignored != 'True'}
    assert kept[''] == {f.name for f in (ROOT / 'test').glob('test_*.py')}
    assert kept['pure'] | kept['ros'] == kept['']
    assert not kept['pure'] & kept['ros']
    assert 'test_fpc.py' in kept['pure'] and 'test_integration.py' in kept['ros']


def _fake_apt(tmp_path, apt_rc: int) -> Path:
    """A PATH directory whose dpkg-query reports simavr missing (everything else installed)
    and whose apt-get records its arguments in apt.log and exits with ``apt_rc``."""
    bin_dir = tmp_path / 'bin'
    bin_dir.mkdir()
    (bin_dir / 'dpkg-query').write_text(
        '#!/bin/sh\nfor a; do last=$a; done\n'
        '[ "$last" = simavr ] && exit 1\nprintf "install ok installed"\n')
    (bin_dir / 'apt-get').write_text(
        f'#!/bin/sh\necho "$@" >> "{tmp_path}/apt.log"\nexit {apt_rc}\n')
    for f in bin_dir.iterdir():
        f.chmod(0o755)
    return bin_dir


def _up_to_date_venv(tmp_path) -> Path:
    """A venv dev.sh takes as up to date (its stamp is the pins' hash): never touched."""
    venv = tmp_path / 'venv'
    if (venv / 'bin' / 'python').exists():
        return venv
    (venv / 'bin').mkdir(parents=True)
    (venv / 'bin' / 'python').symlink_to(sys.executable)
    pins = b''.join((ROOT / f).read_bytes() for f in ('requirements.txt', 'constraints.txt'))
    (venv / '.chaos_patrol-requirements').write_text(hashlib.sha256(pins).hexdigest() + '\n')
    return venv


def _dev_sh(bin_dir, **env):
    full = {k: v for k, v in os.environ.items() if k != 'CI'}   # a desk unless env says CI
    full.update(PATH=f'{bin_dir}:{os.environ["PATH"]}',
                CHAOS_PATROL_VENV=str(_up_to_date_venv(bin_dir.parent)), **env)
    return subprocess.run([str(ROOT / 'scripts' / 'dev.sh'), 'python', '-c', 'pass'],
                          env=full, capture_output=True, text=True, timeout=300)


def test_dev_sh_installs_the_missing_packages_of_its_one_list(tmp_path):
    """Every system package comes from scripts/apt-packages.txt: the missing one, and only
    it, goes to apt-get (the test runs as root in CI, as dev.sh does there)."""
    listed = [line.split('#')[0].strip() for line in
              (ROOT / 'scripts' / 'apt-packages.txt').read_text().splitlines()]
    assert 'simavr' in listed and 'gcc-avr' in listed
    if os.geteuid() != 0:
        pytest.skip('dev.sh only calls apt-get as root or with a password-less sudo')
    proc = _dev_sh(_fake_apt(tmp_path, 0))
    assert proc.returncode == 0, proc.stderr
    calls = (tmp_path / 'apt.log').read_text().splitlines()
    assert calls[0] == 'update -q' and calls[1] == 'install -y -q simavr', calls


def test_dev_sh_says_what_is_missing_and_ci_fails_on_it(tmp_path):
    if os.geteuid() != 0:
        pytest.skip('dev.sh only calls apt-get as root or with a password-less sudo')
    bin_dir = _fake_apt(tmp_path, 100)
    desk = _dev_sh(bin_dir)
    assert desk.returncode == 0, desk.stderr          # a desk goes on, firmware tests skip
    assert 'sudo apt-get install simavr' in desk.stderr
    ci = _dev_sh(bin_dir, CI='true')
    assert ci.returncode == 1
    assert 'CI=true: the system packages are required' in ci.stderr
