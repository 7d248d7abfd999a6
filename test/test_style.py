"""Code style as ROS 2 Python packages check it: flake8 at 99 columns (setup.cfg)."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
# Prefixes of this workplace's and users' home folders, assembled so that this file itself
# does not contain them.
MACHINE_PATHS = tuple('/' + name + '/' for name in ('work', 'root', 'home'))


def test_flake8_is_clean():
    proc = subprocess.run([sys.executable, '-m', 'flake8', 'chaos_patrol', 'test', 'benchmarks',
                           'launch', 'setup.py'], cwd=ROOT, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_no_machine_specific_paths_in_the_sources():
    offenders = []
    for path in list((ROOT / 'chaos_patrol').rglob('*.py')) + list((ROOT / 'config').rglob('*')):
        if path.is_file():
            text = path.read_text(errors='replace')
            for marker in MACHINE_PATHS:
                if marker in text:
                    offenders.append(f'{path.relative_to(ROOT)}: {marker}')
    assert not offenders, offenders
