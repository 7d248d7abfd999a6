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


# import name -> rosdep key of package.xml (exec_depend)
ROSDEP_KEYS = {
    'rclpy': 'rclpy', 'rcl_interfaces': 'rcl_interfaces', 'lifecycle_msgs': 'lifecycle_msgs',
    'std_msgs': 'std_msgs', 'std_srvs': 'std_srvs', 'geometry_msgs': 'geometry_msgs',
    'nav_msgs': 'nav_msgs', 'sensor_msgs': 'sensor_msgs', 'diagnostic_msgs': 'diagnostic_msgs',
    'visualization_msgs': 'visualization_msgs', 'builtin_interfaces': 'builtin_interfaces',
    'ament_index_python': 'ament_index_python', 'tf2_ros': 'tf2_ros_py', 'launch': 'launch',
    'launch_ros': 'launch_ros', 'numpy': 'python3-numpy', 'scipy': 'python3-scipy',
    'serial': 'python3-serial', 'yaml': 'python3-yaml', 'matplotlib': 'python3-matplotlib',
    'cryptography': 'python3-cryptography', 'numba': 'python3-numba',
    'shapely': 'python3-shapely', 'skimage': 'python3-skimage', 'PIL': 'python3-pil',
}
TEST_KEYS = {'pytest': 'python3-pytest', 'hypothesis': 'python3-hypothesis',
             'flake8': 'python3-flake8'}
# optional speed-ups or records with a fallback and a clear message (no rosdep key)
OPTIONAL = {'rosbags', 'mcap', 'mcap_ros2'}


def _imports(paths) -> set[str]:
    import ast
    out = set()
    for path in paths:
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                out |= {a.name.split('.')[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                out.add(node.module.split('.')[0])
    return out


def test_package_xml_lists_exactly_what_the_code_uses():
    """Found 6: package.xml lacked ament_index_python and tf2_ros_py (publish_tf then
    published nothing), listed unused packages and omitted flake8 and colcon for the tests."""
    root = ET.parse(ROOT / 'package.xml').getroot()
    execs = {e.text for e in root.findall('exec_depend')}
    tests = {e.text for e in root.findall('test_depend')}
    code = sorted((ROOT / 'chaos_patrol').rglob('*.py')) + sorted((ROOT / 'launch').glob('*.py'))
    used = _imports(code)
    stdlib = set(sys.stdlib_module_names) | {'chaos_patrol'}
    unknown = used - stdlib - set(ROSDEP_KEYS) - OPTIONAL
    assert not unknown, f'imports without a rosdep key here: {sorted(unknown)}'
    needed = {ROSDEP_KEYS[m] for m in used if m in ROSDEP_KEYS}
    launch_text = ''.join(p.read_text() for p in (ROOT / 'launch').glob('*.py'))
    if any('from rclpy.lifecycle' in p.read_text() for p in code):
        needed.add('lifecycle_msgs')             # rclpy.lifecycle's services
    if "package='robot_state_publisher'" in launch_text:
        needed.add('robot_state_publisher')
    assert needed - execs == set(), f'missing exec_depend: {sorted(needed - execs)}'
    # message packages used only through others still count as used when imported
    assert execs - needed == set(), f'unused exec_depend: {sorted(execs - needed)}'
    test_used = _imports(sorted((ROOT / 'test').glob('*.py')))
    need_tests = {TEST_KEYS[m] for m in test_used if m in TEST_KEYS}
    need_tests |= {'python3-flake8', 'python3-colcon-common-extensions'}   # style, build
    assert need_tests - tests == set(), f'missing test_depend: {sorted(need_tests - tests)}'


def test_the_urdf_is_generated_from_the_sensor_mounts():
    from chaos_patrol.ranging import SENSOR_MOUNTS
    from chaos_patrol.urdf import robot_description
    shipped = (ROOT / 'urdf' / 'chaos_patrol.urdf').read_text()
    assert shipped == robot_description(), 'regenerate: python -m chaos_patrol.urdf'
    robot = ET.fromstring(shipped)
    links = {link.get('name') for link in robot.findall('link')}
    assert {f'ir_{m[0]}' for m in SENSOR_MOUNTS} | {'base_link', 'imu_link'} <= links
    for joint in robot.findall('joint'):
        assert joint.find('parent').get('link') in links
        assert joint.find('child').get('link') in links
