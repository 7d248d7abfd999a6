"""Packaging: colcon builds the package; executables, config and launch files land in place."""

import py_compile
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
EXECUTABLES = ('reference_node', 'controller_node', 'sim_base_node', 'serial_bridge_node',
               'patrol_sim', 'chaos_patrol_keygen', 'chaos_patrol_eval',
               'chaos_patrol_security_eval', 'chaos_patrol_patrol', 'robot_emulator')


@pytest.fixture(scope='module')
def colcon_install(tmp_path_factory):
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


def test_colcon_puts_the_executables_in_lib(colcon_install):
    lib = colcon_install / 'lib' / 'chaos_patrol'
    for name in EXECUTABLES:
        assert (lib / name).is_file(), name


def test_colcon_installs_config_and_launch_files(colcon_install):
    share = colcon_install / 'share' / 'chaos_patrol'
    for name in ('sim.yaml', 'robot.yaml', 'example1.yaml', 'example2.yaml',
                 'sim_office.yaml', 'maps/office.yaml', 'maps/office.pgm', 'maps/room.pgm'):
        assert (share / 'config' / name).is_file(), name
    assert (share / 'launch' / 'patrol_sim.launch.py').is_file()
    assert (share / 'package.xml').is_file()
    assert (colcon_install.parent / 'chaos_patrol' / 'share' / 'ament_index' /
            'resource_index' / 'packages' / 'chaos_patrol').is_file()


def test_installed_patrol_sim_runs_from_the_install_space(colcon_install):
    setup = colcon_install.parent / 'setup.bash'
    exe = colcon_install / 'lib' / 'chaos_patrol' / 'patrol_sim'
    proc = subprocess.run(['bash', '-c', f'source {setup} && {exe} --help'],
                          capture_output=True, text=True, timeout=60, cwd='/')
    assert proc.returncode == 0, proc.stderr
    assert 'usage: patrol_sim' in proc.stdout


def test_versions_agree_and_launch_files_compile():
    xml_version = ET.parse(ROOT / 'package.xml').getroot().find('version').text
    setup_py = (ROOT / 'setup.py').read_text()
    assert f"version='{xml_version}'" in setup_py
    for launch in (ROOT / 'launch').glob('*.py'):
        py_compile.compile(str(launch), doraise=True)
