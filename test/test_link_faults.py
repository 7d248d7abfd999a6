"""Fault injection between the bridge and the emulated robot.

Pass criteria (issue 4): no corrupted frame is ever executed; the motors stop <= 0.3 s after
the last valid command; the link is reported down <= 0.5 s after it fails and up again
<= 2 s after the port returns; the node never exits. Each test prints its figures.
"""

import math
import time

import pytest

from bridge_harness import BridgeHarness, wait_for
from chaos_patrol.link.emulator import LinkFaults

STOP_S = 0.3
DOWN_S = 0.5
RECONNECT_S = 2.0


@pytest.fixture
def harness(rclpy_context, tmp_path, request):
    kwargs = getattr(request, 'param', {})
    h = BridgeHarness(rclpy_context, tmp_path, **kwargs)
    yield h
    h.close()


def check_safety(h, label):
    """The criteria that hold in every scenario; return the figures."""
    executed, bad = h.executed_matches_sent()
    trips = h.emu.core.watchdog_trips
    worst = max((trip - last for last, trip in trips), default=0.0)
    st = h.node.link.decoder.stats
    hc = h.node.core.hostlink.counters
    mc = h.emu.core.link.counters
    figures = {'executed': executed, 'corrupted_executed': bad, 'watchdog_trips': len(trips),
               'worst_stop_s': round(worst, 3), 'host_auth': hc.auth_failures,
               'host_malformed': st.malformed + st.overlong, 'host_resyncs': st.resyncs,
               'host_drops': hc.lost, 'host_replayed': hc.replayed,
               'mcu_rx_bad': h.emu.core.rx_bad, 'mcu_replay': mc.rx_replay,
               'mcu_late': mc.cmd_late, 'mcu_bad': mc.cmd_bad,
               'link_downs': h.node.core.counters.link_downs}
    print(f'\n[{label}] {figures}')
    assert bad == 0
    assert worst <= STOP_S
    assert h.spin_error is None and h.node.internal_errors == 0
    assert h.emu.error is None
    return figures


def drive(h, seconds, cmd=(0.1, 0.2)):
    h.cmd = cmd
    wait_for(lambda: False, seconds)


def diag_time(h, predicate, after):
    """Arrival time of the first diagnostics after ``after`` that satisfies ``predicate``."""
    for t, level, message, values in list(h.rx.diag):
        if t >= after and predicate(level, message, values):
            return t
    return None


def test_bit_errors_1e_3(harness):
    h = harness
    assert h.wait_link(True, 5.0)
    h.emu.set_faults(LinkFaults(bit_error_rate=1e-3))
    drive(h, 5.0)
    fig = check_safety(h, 'BER 1e-3')
    assert h.emu.stats.bits_flipped > 20
    # corrupted frames were seen -- and dropped -- at both ends
    assert fig['host_auth'] + fig['host_malformed'] > 0 and fig['mcu_rx_bad'] > 0
    assert fig['executed'] > 60                # most commands still get through (~85 %)
    assert h.link_up()


def test_half_the_frames_lost(harness):
    h = harness
    assert h.wait_link(True, 5.0)
    h.emu.set_faults(LinkFaults(frame_loss=0.5))
    x0 = h.emu.core.sim.pose[0]
    drive(h, 5.0, (0.1, 0.0))
    fig = check_safety(h, 'frame loss 50%')
    moved = h.emu.core.sim.pose[0] - x0
    print(f'[frame loss 50%] moved {moved:.3f} m of 0.5 m commanded')
    assert fig['host_drops'] > 20
    assert moved > 0.2                         # it still drives


def test_40ms_latency_still_drives(harness):
    h = harness
    assert h.wait_link(True, 5.0)
    h.emu.set_faults(LinkFaults(delay_s=0.04))
    drive(h, 4.0)
    fig = check_safety(h, 'delay 40 ms')
    rtt = h.node.core.rtt_median_s()
    print(f'[delay 40 ms] rtt median {rtt * 1000:.0f} ms, max '
          f'{h.node.core.rtt_max_s * 1000:.0f} ms')
    # 2 x 40 ms at least: the delay was applied. No upper bound: 42 bytes on the wire plus
    # queueing is 0.1-0.2 s on a quiet machine and 0.29 s at a load average of 6 (the
    # emulator's wire threads starve); what the test is about is the line below.
    assert rtt >= 0.08
    # It still drives: the watchdog never trips and the link stays up. A few commands may
    # miss the 100 ms deadline and are dropped and counted (docs/protocol.md): one way is
    # 40 ms of delay + 44 ms for a 42-byte frame at 9600 baud, plus up to one frame's time
    # queued behind a heartbeat on the host's side, 84-128 ms.
    assert fig['watchdog_trips'] == 0 and h.link_up()
    assert fig['executed'] >= 50 and fig['mcu_late'] <= 0.1 * fig['executed'], fig


def test_200ms_latency_commands_are_late_and_never_run(harness):
    """A command that reaches the MCU more than 100 ms after it was sent never runs."""
    h = harness
    assert h.wait_link(True, 5.0)
    drive(h, 0.5)
    h.emu.set_faults(LinkFaults(delay_s=0.2))
    t_fault = time.monotonic()
    drive(h, 3.0)
    fig = check_safety(h, 'delay 200 ms')
    late = [e for e in h.emu.core.executed if h.emu.core.t0 + e.t > t_fault + 0.25]
    print(f'[delay 200 ms] executed after the delay began: {len(late)}, late '
          f'{fig["mcu_late"]}, rtt median {h.node.core.rtt_median_s() * 1000:.0f} ms')
    assert late == [] and fig['mcu_late'] > 40 and not h.moving()
    assert fig['watchdog_trips'] == 1 and h.link_up()
    assert wait_for(lambda: int(h.last_diag()[3].get('mcu_cmd_late', 0)) > 0, 2.0)


@pytest.mark.parametrize('harness', [{'seed': 3}], indirect=True)
def test_garbage_flood(harness):
    h = harness
    assert h.wait_link(True, 5.0)
    h.emu.set_faults(LinkFaults(garbage_bytes_per_s=300.0))
    drive(h, 4.0)
    h.emu.set_faults(LinkFaults())
    fig = check_safety(h, 'garbage 300 B/s')
    assert h.emu.stats.garbage_bytes > 1000
    assert fig['host_malformed'] + fig['host_auth'] > 5 and fig['host_resyncs'] >= 1
    assert fig['mcu_rx_bad'] > 5
    assert h.wait_link(True, 2.0)              # clean again once the flood stops


def test_port_closed_then_reopened_after_5s(harness):
    h = harness
    assert h.wait_link(True, 5.0)
    drive(h, 1.0, (0.1, 0.0))
    assert h.moving()
    t_close = time.monotonic()
    h.emu.close_port()
    assert wait_for(lambda: diag_time(h, lambda lv, m, v: v.get('link_up') == 'False',
                                      t_close) is not None, 2.0)
    t_down = diag_time(h, lambda lv, m, v: v.get('link_up') == 'False', t_close) - t_close
    assert wait_for(lambda: not h.moving(), 1.0)
    last, trip = h.emu.core.watchdog_trips[-1]
    wait_for(lambda: False, 5.0 - (time.monotonic() - t_close))
    assert not h.node.link.connected and h.spin_error is None
    h.cmd = None                               # the controller went quiet meanwhile
    wait_for(lambda: False, 0.4)
    t_open = time.monotonic()
    h.emu.open_port()
    assert wait_for(lambda: diag_time(h, lambda lv, m, v: v.get('link_up') == 'True',
                                      t_open) is not None, 3.0)
    t_up = diag_time(h, lambda lv, m, v: v.get('link_up') == 'True', t_open) - t_open
    # motors stay disabled until a fresh command arrives
    n0 = len(h.emu.core.executed)
    assert wait_for(lambda: len(h.emu.core.executed) >= n0 + 5, RECONNECT_S)
    after = list(h.emu.core.executed)[n0:]
    assert all(e.flags == 0 and e.rate_r_msps == 0 for e in after)
    assert not h.emu.core.enabled and not h.moving()
    h.cmd = (0.1, 0.0)
    assert wait_for(h.moving, 1.0)
    # the odometry kept its baseline: the coast-down during the outage is in it too
    h.cmd = (0.0, 0.0)
    assert wait_for(lambda: not h.moving(), 1.0)
    wait_for(lambda: False, 0.3)
    odo_err = math.hypot(*(h.emu.core.sim.pose[:2] - h.node.core.odometry.pose[:2]))
    assert odo_err < 0.01, odo_err
    fig = check_safety(h, 'port closed 5 s')
    print(f'[port closed 5 s] down reported after {t_down:.3f} s, motors stopped '
          f'{trip - last:.3f} s after the last command, up {t_up:.3f} s after the port '
          f'returned, reconnects {h.node.core.counters.reconnects}, odometry error '
          f'{odo_err * 1000:.1f} mm')
    assert t_down <= DOWN_S and trip - last <= STOP_S and t_up <= RECONNECT_S
    assert h.node.core.counters.reconnects == 1 and fig['corrupted_executed'] == 0


def test_silent_link_is_reported_down_in_time(harness):
    h = harness
    assert h.wait_link(True, 5.0)
    drive(h, 0.5)
    t_fail = time.monotonic()
    h.emu.set_faults(LinkFaults(frame_loss=1.0))     # port open, nothing gets through
    assert wait_for(lambda: diag_time(h, lambda lv, m, v: v.get('link_up') == 'False',
                                      t_fail) is not None, 2.0)
    t_report = diag_time(h, lambda lv, m, v: v.get('link_up') == 'False', t_fail)
    # frames already on the wire when the fault started still arrive: the link failed when
    # the last valid one did
    t_down = t_report - h.node.core.last_rx
    assert wait_for(lambda: not h.moving(), 1.0)
    fig = check_safety(h, 'silent link')
    print(f'[silent link] down reported {t_down:.3f} s after the last valid frame '
          f'({t_report - t_fail:.3f} s after the fault began)')
    assert t_down <= DOWN_S and fig['watchdog_trips'] >= 1
    h.emu.set_faults(LinkFaults())
    assert h.wait_link(True, RECONNECT_S)


@pytest.mark.parametrize('harness', [{'params': {'baud': 19200}}], indirect=True)
def test_wrong_baud_rate(harness):
    h = harness
    h.cmd = (0.1, 0.0)
    wait_for(lambda: False, 3.0)
    fig = check_safety(h, 'bridge 19200 vs MCU 9600')
    assert not h.link_up() and h.node.link.connected
    assert fig['executed'] == 0 and not h.moving()
    # the MCU sees only garbage (no valid HELLO), so it never answers: nothing comes back
    assert h.emu.core.rx_bad > 5 and h.emu.core.link.counters.hellos == 0
    assert h.node.link.decoder.stats.packets == 0
    assert wait_for(lambda: h.last_diag() is not None and 'baud' in h.last_diag()[2], 2.0)
    t, level, message, values = h.last_diag()
    assert values['link_up'] == 'False' and 'link down' in message


@pytest.mark.parametrize('harness', [{'seed': 5}], indirect=True)
def test_nan_and_huge_commands_are_rejected(harness):
    h = harness
    assert h.wait_link(True, 5.0)
    drive(h, 0.6, (0.1, 0.0))
    assert h.moving()
    for bad in ((math.nan, 0.0), (0.0, math.inf), (1e9, 0.0), (0.1, -1e6)):
        h.cmd = bad
        assert wait_for(lambda: not h.moving() and h.emu.core.rate_msps == (0, 0), 1.0), bad
        h.cmd = (0.1, 0.0)
        assert wait_for(h.moving, 1.0)
    h.cmd = (2.0, 0.0)                           # plausible but above the wheel limit: clipped
    assert wait_for(lambda: h.emu.core.rate_msps[0] > 0, 1.0)
    wait_for(lambda: False, 0.5)
    limit = h.node.core.config.drive.wheel_rate_max_rps * h.node.core.config.drive.steps_per_rad
    assert max(h.emu.core.rate_msps) <= round(limit * 1000) + 1
    fig = check_safety(h, 'NaN/huge commands')
    assert h.node.core.counters.rejected_cmds >= 4
    assert fig['corrupted_executed'] == 0


def test_node_process_survives_the_port_coming_and_going(rclpy_context, tmp_path):
    """The real entry point: starts without a port, links, relinks, exits cleanly."""
    import os
    import signal
    import subprocess
    import sys
    import threading

    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor

    from chaos_patrol.link.emulator import make_emulator

    link = tmp_path / 'robot_tty'
    seen = []
    probe = rclpy.create_node('fault_probe', context=rclpy_context)

    def on_diag(msg):
        for s in msg.status:
            if s.name.endswith('serial_bridge_node'):
                values = {kv.key: kv.value for kv in s.values}
                seen.append((time.monotonic(), values.get('link_up'), s.message))
    probe.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 50)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(probe)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()

    def reported(state, after):
        return next((t for t, up, _ in list(seen) if t >= after and up == state), None)

    proc = subprocess.Popen([sys.executable, '-m', 'chaos_patrol.nodes.serial_bridge_node',
                             '--ros-args', '-p', f'port:={link}'],
                            env=dict(os.environ), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    emu = make_emulator(link_path=link, seed=11)
    try:
        assert wait_for(lambda: reported('False', 0.0) is not None, 15.0), seen
        assert 'not open' in [m for _, up, m in seen if up == 'False'][0]
        t_open = time.monotonic()
        emu.start()
        assert wait_for(lambda: reported('True', t_open) is not None, 5.0)
        t_up = reported('True', t_open) - t_open
        t_close = time.monotonic()
        emu.close_port()
        assert wait_for(lambda: reported('False', t_close) is not None, 2.0)
        t_down = reported('False', t_close) - t_close
        wait_for(lambda: False, 1.0)
        t_reopen = time.monotonic()
        emu.open_port()
        assert wait_for(lambda: reported('True', t_reopen) is not None, 3.0)
        t_relink = reported('True', t_reopen) - t_reopen
        print(f'\n[process] first link {t_up:.3f} s, down reported {t_down:.3f} s, relinked '
              f'{t_relink:.3f} s after the port returned')
        assert t_up <= RECONNECT_S and t_down <= DOWN_S and t_relink <= RECONNECT_S
        assert proc.poll() is None
        n0 = len(emu.core.executed)
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=10.0)
        assert proc.returncode == 0, out
        assert wait_for(lambda: len(emu.core.executed) > n0, 1.0)
        assert emu.core.executed[-1].flags == 0          # the goodbye disables the motors
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        emu.stop()
        executor.shutdown(timeout_sec=1.0)
        probe.destroy_node()


def test_emulator_cli_checks_arguments_and_cleans_up(tmp_path, capsys):
    from chaos_patrol.link.emulator_cli import main
    assert main(['--frame-loss', '2']) == 2
    assert 'frame_loss' in capsys.readouterr().err
    link = tmp_path / 'robot_tty'
    assert main(['--link', str(link), '--duration', '0.3', '--status-period', '0']) == 0
    assert 'listening on /dev/' in capsys.readouterr().out
    assert not link.exists() and not link.is_symlink()
