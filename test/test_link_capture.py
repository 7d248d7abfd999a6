"""Confidentiality of protocol v2: 60 s of captured traffic, played in simulated time.

The bridge's session logic (:class:`BridgeCore`) and the emulated MCU (:class:`McuCore` with
its simulated robot) talk through an in-memory 9600-baud wire on a simulated clock, so a
minute of a driving patrol (with a re-handshake in the middle) takes a few seconds of CPU.
The eavesdropper's capture is every frame on that wire. It must contain no field of any
command or telemetry in clear, and no two frames may share a CCM nonce.
"""

import math

import numpy as np

from chaos_patrol.keys import DEMO_LINK_KEY
from chaos_patrol.link import protocol as p
from chaos_patrol.link.emulator import EmulatorConfig, McuCore
from chaos_patrol.link.host import BridgeConfig, BridgeCore, LinkCounters
from chaos_patrol.ranging import IRArray, RangingConfig
from chaos_patrol.robot import DiffDriveSim, RobotParams

BYTE_S = 10 / 9600


class SimWire:
    """Both directions of a 9600-baud line on a simulated clock, recording every frame."""

    def __init__(self, clock):
        self.clock = clock
        self.decoder = p.StreamDecoder(p.TO_HOST)
        self.counters = LinkCounters()
        self.connected = True
        self.generation = 1
        self.last_error = ''
        self.busy = {'down': 0.0, 'up': 0.0}
        self.queue = {'down': [], 'up': []}
        self.capture = []                           # (t, direction, frame)
        self._in = []

    def _put(self, way, frame):
        start = max(self.clock(), self.busy[way])
        self.busy[way] = start + len(frame) * BYTE_S
        self.queue[way].append((self.busy[way], frame))
        self.capture.append((start, way, frame))

    def send(self, frame):                          # the bridge's side
        self._put('down', frame)
        return True

    def drain(self):
        out, self._in = self._in, []
        return out

    def deliver(self, core, now):
        """Move every frame that finished its bytes by ``now``."""
        while self.queue['down'] and self.queue['down'][0][0] <= now:
            t, frame = self.queue['down'].pop(0)
            for reply in core.receive(frame, t):
                self._put('up', reply)
        while self.queue['up'] and self.queue['up'][0][0] <= now:
            t, frame = self.queue['up'].pop(0)
            self._in.extend((t, pk) for pk in self.decoder.feed(frame))


def run_capture(seconds=60.0, dt=0.002):
    clock_t = [0.0]

    def clock():
        return clock_t[0]
    wire = SimWire(clock)
    bridge = BridgeCore(BridgeConfig(), wire, DEMO_LINK_KEY, clock=clock)
    sim = DiffDriveSim(RobotParams(), np.random.default_rng(0), pose=(1.0, 1.0, 0.0))
    ir = IRArray(RangingConfig(area_width_m=3.0, area_height_m=3.0), np.random.default_rng(2))
    core = McuCore(EmulatorConfig(), sim, ir, np.random.default_rng(1),
                   link_key=DEMO_LINK_KEY, boot_counter=77)
    sealed = []                                     # (wire frame, plaintext message)
    nonces = []                                     # (IV, direction, counter) of every seal
    send = core.link._send
    host_seal = bridge.hostlink._seal

    def mcu_spy(session, msg):
        ctr = session.tx_ctr
        frames = send(session, msg)
        sealed.extend((f, msg) for f in frames)
        nonces.extend((session.iv, 1, ctr) for _ in frames)
        return frames

    def host_spy(msg):
        ctr = bridge.hostlink.tx_counter
        frame = host_seal(msg)
        if frame is not None:
            nonces.append((bridge.hostlink._keys.iv, 0, ctr))
            sealed.append((frame, msg))
        return frame
    core.link._send = mcu_spy
    bridge.hostlink._seal = host_spy
    next_cmd = next_hb = 0.0
    rekeyed = False
    while clock_t[0] < seconds:
        t = clock_t[0] = clock_t[0] + dt
        wire.deliver(core, t)
        for frame in core.advance(t):
            wire._put('up', frame)
        bridge.poll()
        if t >= next_cmd:
            next_cmd += 0.05
            bridge.on_cmd_vel(0.1 + 0.05 * math.sin(t), 0.4 * math.sin(0.3 * t))
            bridge.command_tick()
        if t >= next_hb:
            next_hb += 0.5
            bridge.heartbeat()
        if t > seconds / 2 and not rekeyed:         # a second session half way
            rekeyed = True
            bridge.hostlink.drop()
    return wire, bridge, core, sealed, nonces


def test_sixty_seconds_of_traffic_leak_no_field_and_no_nonce_twice():
    wire, bridge, core, sealed, nonces = run_capture()
    frames = [f for _, _, f in wire.capture]
    packets = [p.decode_block(f[:-1]).raw() for f in frames if len(f) > 1]   # COBS undone
    commands = [m for _, _, m in bridge.sent]
    telemetry = [m for _, m in sealed if isinstance(m, p.Telemetry)]
    print(f'\n[capture] 60 s: {len(frames)} frames ({sum(map(len, frames))} bytes), '
          f'{len(commands)} commands, {len(telemetry)} telemetry, '
          f'{core.link.counters.sessions} sessions, executed {len(core.executed)}')
    assert len(commands) > 1000 and len(telemetry) > 800 and core.link.counters.sessions == 2
    assert len(core.executed) > 1000 and bridge.counters.telemetry_rejected == 0
    # no field in clear: not at its own place in its frame, and no whole command body or IR
    # block anywhere in the capture
    n_fields = 0
    for frame, msg in sealed:
        if not isinstance(msg, (p.Command, p.Telemetry)):
            continue
        raw = p.decode_block(frame[:-1]).raw()
        body = msg.pack()
        spans = ((1, 5), (5, 9), (9, 13)) if isinstance(msg, p.Command) else \
            ((0, 3), (3, 6), (6, 9), (9, 11), (12, 22))
        for a, b in spans:
            if len(set(body[a:b])) > 1:            # constant bytes say nothing either way
                n_fields += 1
                assert raw[4 + a:4 + b] != body[a:b], (type(msg).__name__, a)
    everywhere = {m.pack() for _, m in sealed if isinstance(m, p.Command)} | \
        {m.pack()[12:22] for _, m in sealed if isinstance(m, p.Telemetry)}
    leaked = [w for w in everywhere if any(w in pk for pk in packets)]
    assert n_fields > 5000 and len(everywhere) > 1000 and leaked == []
    # every frame on its own nonce: (session IV, direction, full counter) never repeats
    assert len(set(nonces)) == len(nonces) > 2000
    hellos = [p.decode_block(f[:-1]).clear for f in frames
              if len(f) > 1 and f[2] == p.MsgType.HELLO]
    assert len(set(hellos)) == len(hellos) >= 2
    assert len(nonces) + len(hellos) == len([f for f in frames if len(f) > 1])


def test_authenticated_but_implausible_telemetry_never_moves_the_odometry():
    """A frame with a valid MIC whose step counters jump: rejected, counted, pose untouched."""
    wire, bridge, core, sealed, nonces = run_capture(seconds=3.0)
    assert bridge.link_up
    pose = bridge.odometry.pose.copy()
    t = wire.clock()
    ms = int((t - core.t0) * 1000) + 30
    steps = core.sim.step_counts
    jump = core.link.telemetry(ms, int(steps[0]) + 20000, int(steps[1]), 0, 0, (500,) * 8)
    gyro = core.link.telemetry(ms + 1, int(steps[0]), int(steps[1]), 30000, 0, (500,) * 8)
    for frame in jump + gyro:
        wire._put('up', frame)
    wire.deliver(core, t + 0.1)
    assert bridge.poll() == []
    assert bridge.counters.telemetry_rejected == 2
    assert 'step jump' in bridge.last_rejection or 'yaw rate' in bridge.last_rejection
    assert (bridge.odometry.pose == pose).all()
