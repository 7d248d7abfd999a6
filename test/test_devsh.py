"""scripts/dev.sh: the set-up script of the README commands and CI."""

import os
import subprocess
import sys
from pathlib import Path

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
