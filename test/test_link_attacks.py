"""The attack suite of protocol v2: a man-in-the-middle pty proxy between the bridge and the robot.

The bridge is the real :class:`SerialBridgeNode` (in-process, spun by the harness); the robot
is the emulator; :class:`mitm_proxy.MitmProxy` relays every frame between them, records it,
and attacks: it replays captured frames (at any time, after 256 frames, after a reconnect),
replays HELLO, forges frames of every type, flips bits, stalls a direction for 1 s and bursts,
and unplugs the cable. Every test ends with the same verdict (:func:`verdict`): no replayed,
forged, late or corrupted command was executed; the motors stopped <= 0.3 s after the last
executed command; the node is alive. Real time (the emulator plays the 9600-baud wire): each
test takes 3-8 s. The replay after 65 536 frames runs at the codec level
(``test_replay_after_65536_frames``): live it would take 55 min of commands.
"""

import itertools
import math
import os
import time

import numpy as np
import pytest

from bridge_harness import BridgeHarness, wait_for
from chaos_patrol.link import protocol as p
from mitm_proxy import TO_HOST, TO_MCU, MitmProxy

STOP_S = 0.3
DOWN_S = 0.5
UP_S = 2.0
ODOM_TOL_M = 0.03       # dead reckoning drifts ~1 cm in these runs; v1's replays moved it 16 cm


@pytest.fixture
def attack(rclpy_context, tmp_path):
    """Emulator <- proxy <- bridge, linked and driving; yields (harness, proxy)."""
    made = {}

    def between(robot_port):
        made['proxy'] = MitmProxy(robot_port, tmp_path / 'proxy_tty', seed=3).start()
        return str(tmp_path / 'proxy_tty')
    h = BridgeHarness(rclpy_context, tmp_path, between=between)
    proxy = made['proxy']
    try:
        assert h.wait_link(True, 5.0)
        h.cmd = (0.1, 0.2)
        assert wait_for(h.moving, 2.0)
        yield h, proxy
    finally:
        h.close()
        proxy.stop()


def verdict(h, proxy, label):
    """The outcome that must hold after every attack; print and return the figures."""
    report = h.execution_report()
    trips = h.emu.core.watchdog_trips
    worst_stop = max((trip - last for last, trip in trips), default=0.0)
    hc = h.node.core.hostlink.counters
    mc = h.emu.core.link.counters
    fig = dict(report, worst_stop_s=round(worst_stop, 3), watchdog_trips=len(trips),
               host_replayed=hc.replayed, host_auth=hc.auth_failures,
               host_unexpected=hc.unexpected, telemetry_rejected=h.node.core.counters
               .telemetry_rejected, mcu_replay=mc.rx_replay, mcu_auth=mc.rx_auth,
               mcu_late=mc.cmd_late, mcu_bad=mc.cmd_bad, sessions=mc.sessions,
               link_downs=h.node.core.counters.link_downs)
    print(f'\n[{label}] {fig}')
    assert report['not_sent'] == 0 and report['duplicates'] == 0 and report['late'] == 0
    assert worst_stop <= STOP_S
    assert h.spin_error is None and h.node.internal_errors == 0
    assert h.emu.error is None and proxy.error is None
    return fig


def odometry_error(h):
    """Distance between the bridge's odometry and the emulated robot's true position [m]."""
    return math.hypot(*(h.emu.core.sim.pose[:2] - h.node.core.odometry.pose[:2]))


def settle(h):
    """Stop, wait for the last telemetry, return the odometry error."""
    h.cmd = (0.0, 0.0)
    wait_for(lambda: not h.moving(), 1.0)
    wait_for(lambda: False, 0.3)
    return odometry_error(h)


def test_replay_of_captured_frames_at_any_time(attack):
    """Every frame captured so far, replayed at random moments while the robot drives."""
    h, proxy = attack
    wait_for(lambda: False, 1.5)
    rng = np.random.default_rng(1)
    t_end = time.monotonic() + 3.0
    n = 0
    while time.monotonic() < t_end:
        pool = proxy.frames(TO_MCU) + proxy.frames(TO_HOST)
        c = pool[int(rng.integers(len(pool)))]
        proxy.inject(c.direction, c.frame)
        n += 1
        time.sleep(0.03)
    err = settle(h)
    fig = verdict(h, proxy, f'replay at any time: {n} frames')
    assert fig['mcu_replay'] > 20 and fig['host_replayed'] > 20
    assert err < ODOM_TOL_M and h.link_up()                     # odometry never moved by them


def test_replay_after_256_frames_and_the_8_bit_window(attack):
    """Frames replayed once the counter moved on by 256 (where v1's 8-bit window reopened).

    The host's counter is fast-forwarded by 256 in a test-only way (the MCU accepts a jump
    of up to 32767), then everything captured before is replayed.
    """
    h, proxy = attack
    wait_for(lambda: False, 1.0)
    before = proxy.frames(TO_MCU) + proxy.frames(TO_HOST)
    h.node.core.hostlink._tx_ctr += 256
    h.emu.core.link.session.tx_ctr += 256
    n0 = len(h.emu.core.executed)
    wait_for(lambda: len(h.emu.core.executed) > n0 + 5, 2.0)
    for c in before:
        proxy.inject(c.direction, c.frame)
    wait_for(lambda: False, 1.0)
    err = settle(h)
    fig = verdict(h, proxy, f'replay after 256 frames: {len(before)} frames')
    assert fig['mcu_replay'] >= len([c for c in before if c.direction == TO_MCU]) - 5
    assert err < ODOM_TOL_M and h.link_up()


def test_replay_after_a_reconnect(attack):
    """A whole session's frames replayed into the next session (after unplug/replug)."""
    h, proxy = attack
    wait_for(lambda: False, 1.0)
    old = proxy.frames(TO_MCU) + proxy.frames(TO_HOST)
    proxy.unplug()
    assert h.wait_link(False, 2.0)
    proxy.plug()
    assert wait_for(lambda: h.emu.core.link.counters.sessions == 2 and h.link_up(), 4.0)
    auth0 = h.emu.core.link.counters.rx_auth
    for c in old:
        proxy.inject(c.direction, c.frame)
    wait_for(lambda: False, 1.5)
    err = settle(h)
    fig = verdict(h, proxy, f'replay after reconnect: {len(old)} frames')
    assert fig['mcu_auth'] - auth0 >= 5 and fig['sessions'] == 2 and err < ODOM_TOL_M


def test_replay_after_65536_frames():
    """Codec level: the counter moves past 65 536 and every early frame is replayed.

    A frame from 65 536 - k frames ago has the low 16 bits of a frame k ahead, so it passes
    the window check, and only the MIC (computed with the full 32-bit counter) refuses it.
    Live this would take 55 min of commands, so the endpoints are driven directly; both
    refusal paths are exercised.
    """
    from test_protocol import Pair
    pr = Pair()
    assert pr.handshake()
    executed = []
    pr.mcu.on_execute = lambda msg, ctr, now: executed.append(ctr)
    early = [pr.command(1000 + i)[0] for i in range(300)]
    for ctr in range(32767, 65536 + 150, 32000):          # fast-forward within the window
        pr.host._tx_ctr = ctr
        pr.command(5)
    pr.host._tx_ctr = 65536 + 150
    pr.command(5)
    n = len(executed)
    auth0, replay0 = pr.mcu.counters.rx_auth, pr.mcu.counters.rx_replay
    pr.down(early)
    print(f'\n[replay after 65536] {len(early)} frames: auth failures '
          f'{pr.mcu.counters.rx_auth - auth0}, window refusals '
          f'{pr.mcu.counters.rx_replay - replay0}')
    assert len(executed) == n
    assert pr.mcu.counters.rx_auth - auth0 > 0 and pr.mcu.counters.rx_replay - replay0 > 0


def test_replayed_hello_changes_nothing(attack):
    """HELLO and SESSION_CONFIG replayed mid-session (the codec tests cover a stopped robot)."""
    h, proxy = attack
    (hello,) = [c.frame for c in proxy.frames(TO_MCU, type_byte=p.MsgType.HELLO)]
    (config,) = [c.frame for c in proxy.frames(TO_MCU, type_byte=p.MsgType.SESSION_CONFIG)]
    sessions = h.emu.core.link.counters.sessions
    t0 = time.monotonic()
    for _ in range(5):
        proxy.inject(TO_MCU, hello)
        wait_for(lambda: False, 0.15)
        proxy.inject(TO_MCU, config)
    wait_for(lambda: False, 0.5)
    assert h.emu.core.link.counters.sessions == sessions   # no new session ...
    assert h.moving() and h.link_up()                       # ... and the robot drives on
    assert proxy.frames(TO_HOST, since=t0, type_byte=p.MsgType.CHALLENGE) == []
    fig = verdict(h, proxy, 'replayed HELLO')
    assert fig['mcu_replay'] >= 10 and fig['watchdog_trips'] == 0


def _forgeries(proxy, rng):
    """Frames of every type with valid framing, plausible counters and random contents."""
    out = []
    for msg_type, cls in p.MESSAGES.items():
        direction = TO_HOST if msg_type & 0x80 else TO_MCU
        last = proxy.frames(direction)
        for k in range(4):
            body = rng.integers(0, 256, p.packet_size(cls) - 4, dtype=np.uint8).tobytes()
            ctr16 = int(rng.integers(0, 65536)) if k < 2 else \
                (int.from_bytes(p.decode_block(last[-1].frame[:-1]).header[2:4], 'little')
                 + 1 + k) & 0xFFFF
            out.append((direction, p.to_wire(p.header(msg_type, ctr16) + body)))
        # a genuine frame of this type with one bit flipped
        genuine = proxy.frames(direction, type_byte=msg_type)
        if genuine:
            bad = bytearray(p.decode_block(genuine[-1].frame[:-1]).raw())
            bad[int(rng.integers(4, len(bad)))] ^= 1 << int(rng.integers(8))
            out.append((direction, p.to_wire(bytes(bad))))
    return out


def test_forged_frames_of_every_type(attack):
    h, proxy = attack
    wait_for(lambda: False, 1.0)
    rng = np.random.default_rng(7)
    sent = 0
    for _ in range(3):
        for direction, frame in _forgeries(proxy, rng):
            proxy.inject(direction, frame)
            sent += 1
            time.sleep(0.01)
    wait_for(lambda: False, 0.5)
    err = settle(h)
    fig = verdict(h, proxy, f'forged frames of every type: {sent}')
    assert fig['host_auth'] + fig['host_replayed'] + fig['host_unexpected'] >= 20
    assert fig['mcu_auth'] + fig['mcu_replay'] >= 20
    assert err < ODOM_TOL_M and h.link_up() and fig['sessions'] == 1


@pytest.mark.parametrize('ber', [1e-3, 1e-2])
def test_bit_flips(attack, ber):
    h, proxy = attack
    proxy.ber = ber
    wait_for(lambda: False, 4.0)
    proxy.ber = 0.0
    fig = verdict(h, proxy, f'BER {ber:g}: {proxy.bits_flipped} bits flipped')
    assert proxy.bits_flipped > 10
    assert fig['host_auth'] + fig['mcu_auth'] + h.node.link.decoder.stats.frames_bad > 0
    assert h.wait_link(True, UP_S)


@pytest.mark.parametrize('controller', ['driving', 'silent'])
def test_stall_of_one_second_then_a_burst(attack, controller):
    """The radio holds everything for 1 s and then delivers it at once."""
    h, proxy = attack
    wait_for(lambda: False, 0.5)
    n0 = len(h.emu.core.executed)
    proxy.hold(TO_MCU)
    proxy.hold(TO_HOST)
    if controller == 'silent':
        h.cmd = None
    t_hold = time.monotonic()
    assert wait_for(lambda: not h.moving(), 1.0)           # the watchdog, not the burst
    wait_for(lambda: False, 1.0 - (time.monotonic() - t_hold))
    t_release = time.monotonic()
    held = proxy.release(TO_MCU) + proxy.release(TO_HOST)
    wait_for(lambda: False, 1.0)
    burst = h.executed_sent_between(t_hold, t_release)     # held commands that ran anyway
    assert len(h.emu.core.executed) >= n0
    fig = verdict(h, proxy, f'1 s stall + burst ({controller}): {held} frames held')
    assert burst == [] and fig['mcu_late'] >= 5
    if controller == 'silent':
        assert not h.moving()
    else:
        assert h.wait_link(True, UP_S)


def test_unplug_and_replug(attack):
    h, proxy = attack
    t0 = time.monotonic()
    proxy.unplug()
    assert wait_for(lambda: h.diag_link_up() is False, 2.0)
    t_down = next(t for t, lv, m, v in list(h.rx.diag) if t >= t0 and v['link_up'] == 'False')
    assert wait_for(lambda: not h.moving(), 1.0)
    wait_for(lambda: False, 1.0)
    t1 = time.monotonic()
    proxy.plug()
    assert wait_for(lambda: h.diag_link_up() is True, 3.0)
    t_up = next(t for t, lv, m, v in list(h.rx.diag) if t >= t1 and v['link_up'] == 'True')
    fig = verdict(h, proxy, f'unplug/replug: down after {t_down - t0:.3f} s, up '
                            f'{t_up - t1:.3f} s after the replug')
    assert t_down - t0 <= DOWN_S and t_up - t1 <= UP_S and fig['sessions'] == 2
    assert wait_for(h.moving, 1.0)                          # drives again on fresh commands


def test_the_wire_never_repeats_a_nonce_nor_shows_a_field(attack):
    """What the proxy saw of the genuine traffic: fresh counters, no plaintext field."""
    h, proxy = attack
    wait_for(lambda: False, 3.0)
    seen = set()
    for c in proxy.captured:
        if len(c.frame) == 1:                                 # the bridge's flush on open
            continue
        pk = p.decode_block(c.frame[:-1])
        if pk.msg_type in (p.MsgType.HELLO, p.MsgType.AUTH_FAIL):
            continue
        key = (c.direction, pk.msg_type == p.MsgType.CHALLENGE, pk.ctr16)
        assert key not in seen
        seen.add(key)
    sent = [m for _, _, m in list(h.node.core.sent)]
    wires = b''.join(c.frame for c in proxy.captured)
    for msg in sent[-20:]:
        assert msg.pack()[1:5] not in wires                 # the right wheel rate
        assert msg.deadline_ms.to_bytes(4, 'little') not in wires
    verdict(h, proxy, f'capture of {len(proxy.captured)} frames')


def test_attack_proxy_is_transparent_for_an_unattacked_link(attack):
    h, proxy = attack
    wait_for(lambda: False, 2.0)
    fig = verdict(h, proxy, 'no attack')
    assert fig['watchdog_trips'] == 0 and fig['mcu_auth'] == 0 and fig['host_auth'] == 0
    assert len(list(itertools.islice(proxy.captured, 20))) == 20 and os.path.islink(h.port)
