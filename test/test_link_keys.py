"""Link keys: chaos_patrol_keygen --link, the EEPROM image, and the bridge with a wrong key."""

import os
import stat

import pytest

from bridge_harness import BridgeHarness, wait_for
from chaos_patrol import keygen, keys
from chaos_patrol.link.crypto import key_check
from chaos_patrol.link.eeprom import (ADDR_BOOT_COUNTER, ADDR_CHECK, ADDR_KEY, EEPROM_MAGIC,
                                      intel_hex, parse_intel_hex)
from chaos_patrol.nodes.common import StartupError


def test_keygen_link_key_and_eeprom_image_are_private_and_agree(tmp_path, capsys):
    key_path, image = tmp_path / 'robot1.link.key', tmp_path / 'robot1.eeprom.hex'
    assert keygen.main(['--link', str(key_path), '--eeprom', str(image)]) == 0
    out = capsys.readouterr().out
    key = keys.load_key(key_path)
    for path in (key_path, image):
        assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert key.hex() not in out and key.hex().upper() not in out
    mem = parse_intel_hex(image.read_text())
    table = bytes(mem[a] for a in range(0x2C))
    assert table[:4] == EEPROM_MAGIC and table[ADDR_KEY:ADDR_KEY + 32] == key
    assert table[ADDR_CHECK:ADDR_CHECK + 4] == key_check(key)
    # a second image of the same key starts another random boot counter
    image2 = tmp_path / 'again.eeprom.hex'
    assert keygen.main(['--link', str(key_path), '--eeprom', str(image2)]) == 0
    mem2 = parse_intel_hex(image2.read_text())
    assert keys.load_key(key_path) == key
    assert bytes(mem2[ADDR_BOOT_COUNTER + i] for i in range(4)) != \
        bytes(mem[ADDR_BOOT_COUNTER + i] for i in range(4))


def test_intel_hex_records_have_the_standard_checksum():
    # the record of the Intel HEX specification's example: 16 bytes at 0x0100
    text = intel_hex(bytes.fromhex('214601360121470136007EFE09D21901'), base=0x0100)
    assert text.splitlines() == [':10010000214601360121470136007EFE09D2190140', ':00000001FF']


def test_keygen_refuses_an_eeprom_image_inside_a_git_tree(tmp_path, capsys):
    (tmp_path / 'repo' / '.git').mkdir(parents=True)
    assert keygen.main(['--link', str(tmp_path / 'k.key'), '--eeprom',
                        str(tmp_path / 'repo' / 'robot.eeprom.hex')]) == 1
    assert 'git work tree' in capsys.readouterr().err
    assert not (tmp_path / 'repo' / 'robot.eeprom.hex').exists()
    with pytest.raises(SystemExit):
        keygen.main([str(tmp_path / 'p.key'), '--eeprom', str(tmp_path / 'x.hex')])


def test_gitignore_covers_the_default_key_and_image_names():
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    lines = open(os.path.join(root, '.gitignore')).read().split()
    assert '*.key' in lines and '*.eeprom.hex' in lines


@pytest.fixture
def key_files(tmp_path):
    robot = tmp_path / 'robot.link.key'
    other = tmp_path / 'other.link.key'
    keys.write_new_key(robot)
    keys.write_new_key(other)
    return robot, other


def test_bridge_with_the_wrong_link_key_never_links_and_says_why(rclpy_context, tmp_path,
                                                                 key_files):
    robot, other = key_files
    h = BridgeHarness(rclpy_context, tmp_path, mcu_link_key=keys.load_key(robot),
                      params={'link_key_file': str(other)})
    try:
        h.cmd = (0.1, 0.0)
        assert wait_for(lambda: h.last_diag() is not None and
                        'rejects our link key' in h.last_diag()[2], 4.0)
        t, level, message, values = h.last_diag()
        print(f'\n[wrong key] {message}')
        assert ord(level) == 2 and values['link_up'] == 'False'     # ERROR
        assert not h.node.core.link_up and h.emu.core.link.session is None
        assert len(h.emu.core.executed) == 0 and not h.moving()
        assert keys.load_key(robot).hex() not in str(values) + message
        assert keys.load_key(other).hex() not in str(values) + message
        assert h.spin_error is None and h.node.internal_errors == 0
    finally:
        h.close()


def test_bridge_with_the_right_link_key_links_without_the_demo_warning(
        rclpy_context, tmp_path, key_files):
    robot, _ = key_files
    h = BridgeHarness(rclpy_context, tmp_path, mcu_link_key=keys.load_key(robot),
                      params={'link_key_file': str(robot)})
    try:
        assert h.wait_link(True, 5.0)
        assert wait_for(lambda: h.last_diag() is not None and
                        h.last_diag()[3]['link_up'] == 'True', 3.0)
        t, level, message, values = h.last_diag()
        assert values['link_key'] == 'link_key_file' and 'demo' not in message
    finally:
        h.close()


def test_an_unreadable_link_key_file_is_a_clear_startup_error(rclpy_context, tmp_path):
    from rclpy.parameter import Parameter

    from chaos_patrol.nodes.serial_bridge_node import SerialBridgeNode
    loose = tmp_path / 'loose.key'
    keys.write_new_key(loose)
    loose.chmod(0o644)
    for path, why in ((tmp_path / 'missing.key', 'cannot access'), (loose, 'chmod 600')):
        with pytest.raises(StartupError, match='link_key_file') as err:
            SerialBridgeNode(context=rclpy_context, parameter_overrides=[
                Parameter('port', value=str(tmp_path / 'none')),
                Parameter('link_key_file', value=str(path))])
        assert why in str(err.value)


def test_emulator_takes_a_link_key_file_and_names_a_bad_one(tmp_path, capsys):
    from chaos_patrol.link.emulator_cli import main
    assert main(['--link-key-file', str(tmp_path / 'missing.key'), '--duration', '0.1']) == 2
    assert 'missing.key' in capsys.readouterr().err
    good = tmp_path / 'robot.link.key'
    keys.write_new_key(good)
    assert main(['--link-key-file', str(good), '--link', str(tmp_path / 'tty'), '--duration',
                 '0.2', '--status-period', '0']) == 0
    assert keys.load_key(good).hex() not in capsys.readouterr().out


@pytest.mark.parametrize('node, parameter', [('reference_node', 'key_file'),
                                             ('serial_bridge_node', 'link_key_file')])
def test_robot_yaml_refuses_the_public_demo_keys(config_dir, tmp_path, node, parameter):
    """config/robot.yaml is the real robot's: started as the user does (its file, under a
    namespace) but without keys, the node stops at start-up and says how to make the key;
    the demo and the simulation (sim.yaml) keep the demo keys with their warning."""
    import subprocess
    import sys

    from chaos_patrol.bringup import free_domain_id, ros_env
    port = tmp_path / 'port.yaml'   # a port that exists, so only the key can stop the bridge
    port.write_text(f'/robot1/serial_bridge_node:\n  ros__parameters:\n    port: {os.devnull}\n')
    proc = subprocess.run(
        [sys.executable, '-m', f'chaos_patrol.nodes.{node}', '--ros-args', '-r', '__ns:=/robot1',
         '--params-file', str(config_dir / 'robot.yaml'), '--params-file', str(port)],
        env=ros_env(free_domain_id()), capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert f"parameter '{parameter}' is empty and allow_demo_keys is false" in proc.stderr
    assert 'chaos_patrol_keygen' in proc.stderr and 'Traceback' not in proc.stderr


@pytest.mark.parametrize('env, exposed', [
    ({}, True),                                                  # Jazzy's default: SUBNET
    ({'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'}, True),
    ({'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SYSTEM_DEFAULT'}, True),
    ({'ROS_AUTOMATIC_DISCOVERY_RANGE': 'localhost'}, False),
    ({'ROS_AUTOMATIC_DISCOVERY_RANGE': 'OFF'}, False),
    ({'ROS_LOCALHOST_ONLY': '1'}, False),                        # the pre-Jazzy variable
    ({'ROS_LOCALHOST_ONLY': '1', 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'}, True),
    ({'ROS_SECURITY_ENABLE': 'true', 'ROS_SECURITY_STRATEGY': 'Enforce'}, False),
    ({'ROS_SECURITY_ENABLE': 'true', 'ROS_SECURITY_STRATEGY': 'Permissive'}, True),
])
def test_graph_exposure_follows_the_ros_discovery_rules(env, exposed):
    from chaos_patrol.nodes.common import graph_exposure
    warning = graph_exposure('the things', env)
    assert (warning is not None) == exposed
    if exposed:
        assert 'the things' in warning and 'ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST' in warning


def test_the_bridge_warns_when_its_cmd_vel_reaches_the_network(rclpy_context, tmp_path,
                                                               monkeypatch, capfd):
    """The radio link is authenticated, but on a laptop with DDS' default discovery anyone on
    the Wi-Fi can publish cmd_vel to the bridge: it says so at start-up."""
    from rclpy.parameter import Parameter

    from chaos_patrol.nodes.serial_bridge_node import SerialBridgeNode
    for scope, expect in (('SUBNET', True), ('LOCALHOST', False)):
        monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', scope)
        node = SerialBridgeNode(context=rclpy_context, parameter_overrides=[
            Parameter('port', value=str(tmp_path / 'none')), Parameter('autostart', value=False)])
        node.destroy_node()
        err = capfd.readouterr().err
        assert ('cmd_vel: anyone there can drive the robot' in err) == expect, err
