"""serial_bridge_node as a managed node: configure opens the port, activate lets commands
enable the motors, deactivate zeroes and disables them.

Found 8 of issue 11: the bridge enabled the motors on the first fresh command after start-up;
nothing could hold a connected robot still without killing the node.
"""

import pytest

from bridge_harness import BridgeHarness, wait_for
from chaos_patrol.nodes.common import lifecycle_state


@pytest.fixture
def harness(rclpy_context, tmp_path):
    h = BridgeHarness(rclpy_context, tmp_path, params={'autostart': False})
    yield h
    h.close()


def enabled(ex) -> bool:
    return bool(ex.flags & 1)


def test_the_lifecycle_gates_the_port_and_the_motors(harness):
    h = harness
    h.cmd = (0.1, 0.0)
    assert lifecycle_state(h.node) == 'unconfigured'
    assert not wait_for(lambda: h.emu.core.hellos > 0, 1.0)      # the port stays closed
    h.node.trigger_configure()
    assert lifecycle_state(h.node) == 'inactive'
    assert h.wait_link(True, 10.0)
    assert wait_for(lambda: len(h.emu.core.executed) > 10, 5.0)
    assert not any(enabled(ex) for ex in h.emu.core.executed)     # inactive: disabled
    assert not h.moving()
    h.node.trigger_activate()
    assert wait_for(lambda: h.moving() and enabled(h.emu.core.executed[-1]), 5.0)
    h.node.trigger_deactivate()
    assert lifecycle_state(h.node) == 'inactive'
    assert wait_for(lambda: not h.moving(), 2.0)
    last = h.emu.core.executed[-1]
    assert not enabled(last) and (last.rate_r_msps, last.rate_l_msps) == (0, 0)
    assert wait_for(lambda: (h.last_diag() or (0, 0, ''))[2].endswith(
        'inactive: motors disabled'), 3.0)
