"""Link protocol v2: crypto against published vectors, layouts, counters, both endpoints.

The endpoints are driven directly (no pty, no ROS): :class:`Pair` wires a
:class:`~chaos_patrol.link.hostlink.HostLink` to a :class:`~chaos_patrol.link.mcu.McuLink`
through their stream decoders, with fixed nonces so every byte is reproducible.
"""

import hashlib
import itertools

import pytest
from cryptography.hazmat.primitives.ciphers.aead import AESCCM
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from chaos_patrol.link import protocol as p
from chaos_patrol.link.cobs import CobsError, cobs_decode, cobs_encode
from chaos_patrol.link.crypto import (DIR_H2M, DIR_M2H, AuthError, Ccm, SessionKeys,
                                      hello_key, hkdf_sha256, key_check)
from chaos_patrol.link.hostlink import HostLink, McuClock, SessionRequest
from chaos_patrol.link.mcu import McuLink, RobotConstants

SETTINGS = settings(max_examples=100, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])
h = bytes.fromhex
KEY = bytes(range(32))
REQUEST = SessionRequest(watchdog_ms=250, telemetry_period_ms=67, max_step_rate=3000,
                         max_step_accel_10=1000)
ROBOT = RobotConstants(max_step_rate=3056, max_step_accel_10=1019)

# ------------------------------------------------------------------ published test vectors
# FIPS 180-4 / the NIST examples
SHA256_VECTORS = [
    (b'', 'e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855'),
    (b'abc', 'ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad'),
    (b'abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq',
     '248d6a61d20638b8e5c026930c3e6039a33ce45964ff2167f6ecedd419db06c1'),
]
# RFC 5869 appendix A, test cases 1-3: (IKM, salt, info, L, OKM)
HKDF_VECTORS = [
    (b'\x0b' * 22, h('000102030405060708090a0b0c'), h('f0f1f2f3f4f5f6f7f8f9'), 42,
     '3cb25f25faacd57a90434f64d0362f2a2d2d0a90cf1a5a4c5db02d56ecc4c5bf34007208d5b887185865'),
    (bytes(range(0x00, 0x50)), bytes(range(0x60, 0xb0)), bytes(range(0xb0, 0x100)), 82,
     'b11e398dc80327a1c8e7f78c596a49344f012eda2d4efad8a050cc4c19afa97c59045a99cac7827271cb4'
     '1c65e590e09da3275600c2f09b8367793a9aca3db71cc30c58179ec3e87c14c01d5c1f3434f1d87'),
    (b'\x0b' * 22, b'', b'', 42,
     '8da4e775a563c18f715f802a063c5a31b8a11f5c5ee1879ec3454e5f3c738d2d9d201395faa4b61a96c8'),
]
# FIPS-197 appendix C.1
AES_VECTOR = ('000102030405060708090a0b0c0d0e0f', '00112233445566778899aabbccddeeff',
              '69c4e0d86a7b0430d8cdb78070b4c55a')
# (key, nonce, aad, plaintext, M, ciphertext || tag): RFC 3610 packet vectors 1 and 2,
# NIST SP 800-38C appendix C examples 1-3 (example 1 has M = 4, the link's tag length)
CCM_VECTORS = [
    ('RFC3610 #1', 'c0c1c2c3c4c5c6c7c8c9cacbcccdcecf', '00000003020100a0a1a2a3a4a5',
     '0001020304050607', '08090a0b0c0d0e0f101112131415161718191a1b1c1d1e', 8,
     '588c979a61c663d2f066d0c2c0f989806d5f6b61dac38417e8d12cfdf926e0'),
    ('RFC3610 #2', 'c0c1c2c3c4c5c6c7c8c9cacbcccdcecf', '00000004030201a0a1a2a3a4a5',
     '0001020304050607', '08090a0b0c0d0e0f101112131415161718191a1b1c1d1e1f', 8,
     '72c91a36e135f8cf291ca894085c87e3cc15c439c9e43a3ba091d56e10400916'),
    ('SP800-38C C.1', '404142434445464748494a4b4c4d4e4f', '10111213141516',
     '0001020304050607', '20212223', 4, '7162015b4dac255d'),
    ('SP800-38C C.2', '404142434445464748494a4b4c4d4e4f', '1011121314151617',
     '000102030405060708090a0b0c0d0e0f', '202122232425262728292a2b2c2d2e2f', 6,
     'd2a1f0e051ea5f62081a7792073d593d1fc64fbfaccd'),
    ('SP800-38C C.3', '404142434445464748494a4b4c4d4e4f', '101112131415161718191a1b',
     '000102030405060708090a0b0c0d0e0f10111213',
     '202122232425262728292a2b2c2d2e2f3031323334353637', 8,
     'e3b201a9f5b71a7a9b1ceaeccd97e70b6176aad9a4428aa5484392fbc1b09951'),
]


@pytest.mark.parametrize('msg, digest', SHA256_VECTORS)
def test_sha256_fips180_vectors(msg, digest):
    assert hashlib.sha256(msg).hexdigest() == digest


@pytest.mark.parametrize('ikm, salt, info, length, okm', HKDF_VECTORS)
def test_hkdf_rfc5869_vectors(ikm, salt, info, length, okm):
    assert hkdf_sha256(ikm, salt, info, length).hex() == okm


@pytest.mark.parametrize('name, key, nonce, aad, pt, m, out', CCM_VECTORS,
                         ids=[v[0] for v in CCM_VECTORS])
def test_ccm_published_vectors(name, key, nonce, aad, pt, m, out):
    aead = AESCCM(h(key), tag_length=m)
    assert aead.encrypt(h(nonce), h(pt), h(aad)).hex() == out
    assert aead.decrypt(h(nonce), h(out), h(aad)) == h(pt)
    if m == 4:                       # the wrapper the link uses
        ccm = Ccm(h(key))
        assert ccm.seal(h(nonce), h(pt), h(aad)).hex() == out
        bad = bytearray(h(out))
        bad[-1] ^= 1
        with pytest.raises(AuthError):
            ccm.open(h(nonce), bytes(bad), h(aad))


def test_key_schedule_is_bound_to_both_nonces_and_never_printed():
    a = SessionKeys.derive(KEY, bytes(8), bytes(8))
    assert len(a.k_h2m) == len(a.k_m2h) == 16 and len(a.iv) == 8
    assert a.k_h2m != a.k_m2h
    assert SessionKeys.derive(KEY, bytes(7) + b'\x01', bytes(8)) != a
    assert SessionKeys.derive(KEY, bytes(8), bytes(7) + b'\x01') != a
    okm = hkdf_sha256(KEY, bytes(16), b'chaos_patrol link v2 session', 40)
    assert a.k_h2m + a.k_m2h + a.iv == okm
    assert 'secret' in repr(a) and a.k_h2m.hex() not in repr(a)
    assert hello_key(KEY) != key_check(KEY) and len(key_check(KEY)) == 4


# ------------------------------------------------------------------ COBS
@pytest.mark.parametrize('raw, encoded', [
    (b'\x00', b'\x01\x01'),
    (b'\x00\x00', b'\x01\x01\x01'),
    (b'\x11\x22\x00\x33', b'\x03\x11\x22\x02\x33'),
    (b'\x11\x22\x33\x44', b'\x05\x11\x22\x33\x44'),
    (b'\x11\x00\x00\x00', b'\x02\x11\x01\x01\x01'),
])
def test_cobs_known_vectors(raw, encoded):
    # the examples of Cheshire and Baker's COBS paper
    assert cobs_encode(raw) == encoded
    assert cobs_decode(encoded) == raw


@SETTINGS
@given(st.binary(max_size=600))
def test_cobs_round_trip_and_zero_free(data):
    enc = cobs_encode(data)
    assert 0 not in enc and len(enc) <= len(data) + 1 + len(data) // 254
    assert cobs_decode(enc) == data


@pytest.mark.parametrize('bad', [b'', b'\x05\x11', b'\x02\x00', b'\x00'])
def test_cobs_rejects_invalid(bad):
    with pytest.raises(CobsError):
        cobs_decode(bad)


# ------------------------------------------------------------------ layouts
EXAMPLES = [
    p.Hello(host_nonce=h('0102030405060708')),
    p.Command(flags=int(p.CommandFlags.ENABLE), rate_r_msps=-2_147_483_648,
              rate_l_msps=2_147_483_647, deadline_ms=0xFFFFFFFF),
    p.Command(flags=0, rate_r_msps=0, rate_l_msps=0, deadline_ms=0),
    p.Heartbeat(host_time_ms=0xFFFFFFFF),
    p.SessionConfig(watchdog_ms=250, telemetry_period_ms=67, max_step_rate=3056,
                    max_step_accel_10=1019),
    p.RobotInfo(250, 67, 3056, 1019, 200, 16, 8, 10, 3300, 9000, 1000),
    p.Telemetry(mcu_time_ms=0xFFFFFF, steps_r=-5, steps_l=2 ** 23 - 1, gyro_raw=-32768,
                status=0xFF, ir_adc=(0, 1023, 512, 1, 1022, 77, 300, 999)),
    p.HeartbeatAck(123456, 654321, 65535, 3, 4, 5, 6),
    p.FaultReport(code=int(p.FaultCode.WATCHDOG), active=0x0101, count=7, detail=-250),
    p.Challenge(h('a1a2a3a4a5a6a7a8'), 4242, 3056, 1019, 2, 0),
    p.AuthFail(h('0102030405060708')),
]
SIZES = {'Hello': 18, 'Command': 23, 'Heartbeat': 14, 'SessionConfig': 18, 'RobotInfo': 29,
         'Telemetry': 32, 'HeartbeatAck': 28, 'FaultReport': 17, 'Challenge': 28,
         'AuthFail': 14}


def test_every_message_fits_one_radio_payload_with_the_documented_size():
    for cls in p.MESSAGES.values():
        assert cls.body_size() <= p.MAX_BODY == 22
        assert p.wire_size(cls) == SIZES[cls.__name__] <= p.MAX_WIRE_FRAME


def _keys():
    return SessionKeys.derive(KEY, h('0001020304050607'), h('1011121314151617'))


def seal_example(msg, counter=7):
    keys = _keys()
    m2h = bool(msg.TYPE & 0x80)
    if msg.TYPE == p.MsgType.HELLO:
        ccm = Ccm(hello_key(KEY))
    else:
        ccm = Ccm(keys.k_m2h if m2h else keys.k_h2m)
    direction = DIR_M2H if m2h else DIR_H2M
    return p.seal(msg, counter, ccm, keys.iv, direction), ccm, keys.iv, direction


@pytest.mark.parametrize('msg', EXAMPLES, ids=lambda m: type(m).__name__)
def test_round_trip_every_message(msg):
    packet, ccm, iv, direction = seal_example(msg)
    wire = p.to_wire(packet)
    assert wire[-1] == 0 and 0 not in wire[:-1] and len(wire) == p.wire_size(type(msg))
    (pk,) = p.StreamDecoder().feed(wire)
    assert pk.raw() == packet and pk.msg_type == msg.TYPE
    assert pk.open(ccm, iv, direction, 7) == msg
    if p.has_mic(msg.TYPE) and msg.TYPE != p.MsgType.HELLO:
        with pytest.raises(AuthError):                   # another counter: another nonce
            pk.open(ccm, iv, direction, 7 + 65536)


@pytest.mark.parametrize('msg', EXAMPLES, ids=lambda m: type(m).__name__)
def test_no_field_travels_in_clear_except_the_nonces(msg):
    packet, *_ = seal_example(msg)
    body = msg.pack()
    clear = packet[p.HEADER_SIZE:p.HEADER_SIZE + msg.CLEAR]
    secret = packet[p.HEADER_SIZE + msg.CLEAR:p.HEADER_SIZE + len(body)]
    assert clear == body[:msg.CLEAR]
    if secret and msg.TYPE != p.MsgType.AUTH_FAIL:
        assert secret != body[msg.CLEAR:]


ZERO_COUNTER = (p.MsgType.HELLO, p.MsgType.SESSION_CONFIG, p.MsgType.CHALLENGE,
                p.MsgType.AUTH_FAIL)


def vector(msg) -> str:
    """Wire bytes of an example under the known-answer keys (docs/protocol.md section 6)."""
    packet, *_ = seal_example(msg, 0 if msg.TYPE in ZERO_COUNTER else 7)
    return p.to_wire(packet).hex()


def test_the_documented_vectors_are_what_the_codec_sends():
    import re
    from pathlib import Path
    doc = (Path(__file__).resolve().parent.parent / 'docs' / 'protocol.md').read_text()
    table = dict(re.findall(r'^\| (\w+) \| [^|]+ \| `([0-9a-f]+)` \|$', doc, re.M))
    first = {}
    for msg in EXAMPLES:
        first.setdefault(type(msg).__name__, msg)
    assert {name: vector(msg) for name, msg in first.items()} == table


def test_command_known_answer():
    """The frame of docs/protocol.md section 3 (C and Python must both produce it)."""
    msg = p.Command(1, 1118907, 424413, 123456)
    packet, *_ = seal_example(msg, counter=7)
    assert p.to_wire(packet).hex() == COMMAND_KAT


COMMAND_KAT = '04020207120389d7320325adea07080e8fc30ca91a4500'


def test_ir_packing_layout_is_little_endian_bitstream():
    packed = p.pack_ir((1, 0, 0, 0, 0, 0, 0, 0x3FF))
    assert packed == b'\x01' + b'\x00' * 7 + b'\xC0\xFF'    # bits 70..79 set
    assert p.unpack_ir(packed) == (1, 0, 0, 0, 0, 0, 0, 0x3FF)


@pytest.mark.parametrize('msg, field', [
    (p.Command(flags=256, rate_r_msps=0, rate_l_msps=0, deadline_ms=0), 'flags'),
    (p.Command(flags=1, rate_r_msps=2 ** 31, rate_l_msps=0, deadline_ms=0), 'rate_r_msps'),
    (p.Heartbeat(host_time_ms=-1), 'host_time_ms'),
    (p.Telemetry(0, 2 ** 23, 0, 0, 0), 'steps_r'),
    (p.Telemetry(0, 0, 0, 0, 0, ir_adc=(1024,) + (0,) * 7), 'ir_adc[0]'),
    (p.Hello(host_nonce=b'short'), 'host_nonce'),
])
def test_out_of_range_fields_are_named(msg, field):
    with pytest.raises(p.ProtocolError, match=field.replace('[', r'\[')):
        msg.pack()


def test_decoder_counts_each_kind_of_bad_frame():
    dec = p.StreamDecoder(p.TO_HOST)
    good, *_ = seal_example(EXAMPLES[6])
    wrong_version = bytearray(good)
    wrong_version[0] = 1
    unknown = bytearray(good)
    unknown[1] = 0x7E
    short = good[:-1]
    to_mcu, *_ = seal_example(EXAMPLES[1])                  # a host frame sent to the host
    frames = dec.feed(b''.join(p.to_wire(bytes(x)) for x in (wrong_version, unknown, short,
                                                             to_mcu))
                      + b'\x07' * 40 + b'\x00' + p.to_wire(good))
    assert [f.raw() for f in frames] == [good]
    s = dec.stats
    assert (s.version_errors, s.malformed, s.overlong) == (1, 3, 1)
    assert s.packets == 1 and s.resyncs == 1


# ------------------------------------------------------------------ counters
COUNTER_EDGES = [(0, 0, None), (0, 1, 1), (0, 32767, 32767), (0, 32768, None),
                 (65535, 0, 65536), (65536, 0, None), (65536, 32767, 98303),
                 (65536, 32768, None), (2 ** 31 - 1, 0, 2 ** 31)]


@pytest.mark.parametrize('last, ctr16, expected', COUNTER_EDGES)
def test_counter_window_edges(last, ctr16, expected):
    assert p.reconstruct_counter(last, ctr16) == expected


@SETTINGS
@given(st.integers(0, 2 ** 31), st.integers(1, 32767))
def test_counter_reconstruction_recovers_any_newer_counter(last, gap):
    assert p.reconstruct_counter(last, (last + gap) & 0xFFFF) == last + gap
    assert p.reconstruct_counter(last + gap, last & 0xFFFF) is None       # older: refused


# ------------------------------------------------------------------ the two endpoints
class Pair:
    """A HostLink and a McuLink joined through their decoders, with fixed nonces."""

    def __init__(self, host_key=KEY, mcu_key=KEY, request=REQUEST, boot=7):
        nonces = (bytes([i]) * 8 for i in itertools.count(1))
        self.host = HostLink(host_key, request, lambda n: next(nonces))
        self.mcu = McuLink(mcu_key, boot, ROBOT)
        self.to_host = p.StreamDecoder(p.TO_HOST)
        self.t = 0.0
        self.up_msgs = []
        self.captured_down = []              # every frame the host sent
        self.captured_up = []                # every frame the MCU sent

    @property
    def ms(self):
        return int(self.t * 1000)

    def down(self, frames):
        """Host -> MCU; the MCU's answers go back up."""
        for f in frames:
            self.captured_down.append(f)
            self.up(self.mcu.receive(f, self.ms))

    def up(self, frames):
        out = []
        for f in frames:
            self.captured_up.append(f)
            for pk in self.to_host.feed(f):
                replies, msg = self.host.receive(pk, self.t)
                if msg is not None:
                    self.up_msgs.append(msg)
                out += replies
        self.down(out)

    def handshake(self):
        self.t += 0.2                        # the MCU takes at most one HELLO per 100 ms
        self.down([self.host.hello(self.t)])
        return self.host.up

    def stop(self):
        """A command with ENABLE clear (what the host's silence achieves via the watchdog)."""
        return self.command(0, flags=0)

    def command(self, rate=1000, flags=1):
        self.t += 0.05
        wire, msg = self.host.command(flags, rate, rate, self.t)
        self.down([wire])
        return wire, msg


@pytest.fixture
def pair():
    pr = Pair()
    assert pr.handshake()
    return pr


def test_handshake_authenticates_both_ends_and_agrees_on_the_session(pair):
    assert pair.mcu.session is not None and pair.mcu.counters.sessions == 1
    info = pair.host.robot_info
    assert (info.watchdog_ms, info.telemetry_period_ms, info.max_step_rate,
            info.max_step_accel_10) == (250, 67, 3000, 1000)
    assert pair.mcu.session.watchdog_ms == 250 and not pair.mcu.enabled
    assert pair.host.challenge.mcu_nonce[:4] == (7).to_bytes(4, 'little')   # boot counter


def test_commands_execute_once_and_replays_never(pair):
    executed = []
    pair.mcu.on_execute = lambda msg, ctr, now: executed.append(ctr)
    wire, _ = pair.command(1000)
    assert pair.mcu.enabled and pair.mcu.rate_msps == (1000, 1000)
    pair.down([wire, wire])                               # replayed at once
    for _ in range(300):                                  # ... and after 300 more frames
        pair.command(2000)
    pair.down([wire])
    assert len(executed) == 301 == len(set(executed))
    assert pair.mcu.counters.rx_replay == 3 and pair.mcu.rate_msps == (2000, 2000)


def test_late_and_too_early_commands_are_not_executed(pair):
    pair.command(1000)
    wire, msg = pair.host.command(1, 5000, 5000, pair.t)
    pair.t += 0.15                                        # the radio held it 150 ms
    pair.down([wire])
    assert pair.mcu.counters.cmd_late == 1 and pair.mcu.rate_msps == (1000, 1000)
    # an authenticated command whose deadline lies 300 ms ahead: refused, motors off
    ccm = pair.host._h2m
    forged = p.Command(1, 5000, 5000, (pair.ms + 300) & 0xFFFFFFFF)
    ctr = pair.host._tx_ctr
    pair.host._tx_ctr += 1
    pair.down([p.to_wire(p.seal(forged, ctr, ccm, pair.host._keys.iv, DIR_H2M))])
    assert pair.mcu.counters.cmd_bad == 1 and not pair.mcu.enabled
    assert pair.mcu.status() & p.Status.CMD_REFUSED


def test_a_rate_above_the_session_limit_is_refused_not_clipped(pair):
    pair.command(1000)
    pair.command(3_000_001)                               # limit 3000 steps/s
    assert not pair.mcu.enabled and pair.mcu.rate_msps == (0, 0)
    faults = [m for m in pair.up_msgs if isinstance(m, p.FaultReport)]
    assert faults[-1].code == p.FaultCode.BAD_COMMAND and faults[-1].detail == 3
    pair.command(3_000_000)                               # at the limit: fine again
    assert pair.mcu.enabled and pair.mcu.rate_msps == (3_000_000, 3_000_000)


def test_watchdog_stops_the_motors_after_its_session_time(pair):
    pair.command(1000)
    t_exec = pair.ms
    for ms in range(t_exec, t_exec + 400):
        pair.up(pair.mcu.poll(ms))
        if not pair.mcu.enabled:
            break
    assert ms - t_exec == 251 and pair.mcu.watchdog_tripped
    faults = [m for m in pair.up_msgs if isinstance(m, p.FaultReport)]
    assert faults[-1].code == p.FaultCode.WATCHDOG and faults[-1].detail == 251


def test_a_replayed_hello_changes_nothing(pair):
    pair.command(1000)
    hello = pair.captured_down[0]
    session = pair.mcu.session
    pair.t += 0.2
    n_up = len(pair.captured_up)
    pair.down([hello])                      # while the motors run: not even answered
    assert pair.mcu.session is session and pair.mcu.enabled
    assert len(pair.captured_up) == n_up and pair.mcu.counters.rx_replay == 1
    pair.stop()
    pair.t += 0.2
    pair.down([hello])                      # motors off: a CHALLENGE, the session kept
    assert pair.captured_up[-1][2] == p.MsgType.CHALLENGE and pair.mcu.session is session
    pair.command(2000)                      # ... and the session goes on
    assert pair.mcu.rate_msps == (2000, 2000)
    # replaying the old SESSION_CONFIG too gets nothing: the pending keys are new
    pair.down([pair.captured_down[1]])
    assert pair.mcu.session is session and pair.mcu.counters.rx_auth == 1


def test_frames_of_an_earlier_session_fail_after_a_new_handshake(pair):
    old = [pair.command(1000 + i)[0] for i in range(5)]
    pair.stop()
    assert pair.handshake() and pair.mcu.counters.sessions == 2
    executed = []
    pair.mcu.on_execute = lambda msg, ctr, now: executed.append(ctr)
    pair.down(old)
    assert executed == [] and not pair.mcu.enabled


def test_wrong_key_never_brings_the_link_up_and_auth_fail_is_rate_limited():
    pr = Pair(mcu_key=bytes(32))
    for _ in range(10):
        pr.t += 0.1
        pr.down([pr.host.hello(pr.t)])
    assert not pr.host.up and pr.mcu.session is None
    notices = [f for f in pr.captured_up if f[2] == p.MsgType.AUTH_FAIL]
    assert len(notices) == 2 and pr.host.counters.auth_fail_notices == 2   # 1 s: 2 answers
    assert pr.mcu.counters.rx_auth == 10
    pr = Pair(mcu_key=None)                               # unprovisioned EEPROM
    assert not pr.handshake() and pr.mcu.counters.rx_auth == 1


@pytest.mark.parametrize('field, request_', [
    ('watchdog_ms', SessionRequest(301, 67, 3000, 1000)),
    ('telemetry_period_ms', SessionRequest(250, 19, 3000, 1000)),
])
def test_out_of_bounds_session_config_is_refused_and_the_old_state_kept(pair, field, request_):
    pair.stop()
    session = pair.mcu.session
    pair.host.request = request_
    assert not pair.handshake()
    assert pair.mcu.session is session and pair.mcu.counters.rx_auth == 0
    assert field in pair.host.problem


def test_host_refuses_a_robot_whose_hard_limits_are_below_its_parameters():
    pr = Pair(request=SessionRequest(250, 67, 4000, 1000))
    assert not pr.handshake() and 'hard limits' in pr.host.problem
    assert pr.mcu.counters.sessions == 0


def test_telemetry_replayed_or_forged_is_dropped_by_the_host(pair):
    pair.t += 0.1
    pair.up(pair.mcu.telemetry(pair.ms, 100, 100, 0, 0, [0] * 8))
    tel = pair.captured_up[-1]
    n = len(pair.up_msgs)
    pair.up([tel])                                        # replayed
    forged = bytearray(pair.mcu.telemetry(pair.ms + 67, 900, 100, 0, 0, [0] * 8)[0])
    forged[8] ^= 0x01                                     # altered in flight
    pair.up([bytes(forged)])
    assert len(pair.up_msgs) == n
    assert pair.host.counters.replayed == 1 and pair.host.counters.auth_failures == 1


def test_robot_info_outside_the_handshake_changes_nothing(pair):
    info = pair.host.robot_info
    s = pair.mcu.session
    r = p.RobotInfo(5000, 1000, 3000, 1000, 200, 8, 8, 10, 3300, 9000, 1000)
    pair.up(pair.mcu._send(s, r))                         # even an authenticated one
    assert pair.host.robot_info is info and pair.host.counters.unexpected == 1


def test_mcu_clock_estimate_uses_the_fastest_round_trip():
    clock = McuClock()
    clock.add(10.0, 10.200, 5000)           # slow: 200 ms round trip
    clock.add(11.0, 11.040, 6020)           # fast: true offset -> mcu = host*1000 - 5000
    clock.add(12.0, 12.300, 7300)
    assert clock.best_rtt_s() == pytest.approx(0.04)
    assert clock.mcu_now_ms(20.0) == 15000


# ------------------------------------------------------------------ hostile input
@SETTINGS
@given(st.binary(max_size=400))
def test_random_bytes_never_yield_an_authenticated_frame(data):
    pr = Pair()
    assert pr.handshake()
    n_up, n_exec = len(pr.up_msgs), []
    pr.mcu.on_execute = lambda msg, ctr, now: n_exec.append(msg)
    pr.up([data])
    pr.down([data])
    assert len(pr.up_msgs) == n_up and n_exec == []


@SETTINGS
@given(st.data())
def test_bit_flips_never_yield_a_frame_that_was_not_sent(data):
    pr = Pair()
    assert pr.handshake()
    sent = {}
    wires = bytearray()
    for i in range(6):
        pr.t += 0.05
        wire, msg = pr.host.command(1, 1000 * i, -1000 * i, pr.t)
        sent[(msg.rate_r_msps, msg.deadline_ms)] = msg
        wires += wire
    for _ in range(data.draw(st.integers(1, 4))):
        bit = data.draw(st.integers(0, len(wires) * 8 - 1))
        wires[bit // 8] ^= 1 << (bit % 8)
    executed = []
    pr.mcu.on_execute = lambda msg, ctr, now: executed.append(msg)
    pr.mcu.receive(bytes(wires), pr.ms)
    for msg in executed:
        assert sent[(msg.rate_r_msps, msg.deadline_ms)] == msg
