"""Link protocol: CRC and COBS against independent answers, round trips, hostile streams."""

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from chaos_patrol.link import protocol as p
from chaos_patrol.link.cobs import CobsError, cobs_decode, cobs_encode
from chaos_patrol.link.crc import crc16_ccitt, crc16_ccitt_bitwise

SETTINGS = settings(max_examples=150, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])

EXAMPLES = [
    p.Hello(nonce=0xBEEF, watchdog_ms=250, telemetry_period_ms=67),
    p.Command(flags=int(p.CommandFlags.ENABLE), rate_r_msps=-2_147_483_648,
              rate_l_msps=2_147_483_647),
    p.Command(flags=0, rate_r_msps=0, rate_l_msps=0),
    p.Heartbeat(host_time_ms=0xFFFFFFFF),
    p.RobotInfo(nonce=1, fw_major=1, fw_minor=2, steps_per_rev=200, microsteps=16, n_ir=8,
                adc_bits=10, wheel_radius_10um=3300, half_track_10um=9000,
                max_step_rate=6111, max_step_accel_10=2037, gyro_lsb_urads=1000,
                watchdog_ms=250, telemetry_period_ms=67),
    p.Telemetry(mcu_time_ms=65535, steps_r=-5, steps_l=2_000_000_000, gyro_raw=-32768,
                status=0xFF, last_cmd_seq=255, ir_adc=(0, 1023, 512, 1, 1022, 77, 300, 999)),
    p.HeartbeatAck(host_time_ms=123456, uptime_ms=654321, rx_ok=65535, rx_bad=3),
    p.FaultReport(code=int(p.FaultCode.WATCHDOG), active=0x0101, count=7, detail=-250),
]


def stream(msgs, start_seq=0):
    """Wire bytes of ``msgs`` with consecutive sequence numbers."""
    return b''.join(p.encode(m, (start_seq + i) & 0xFF) for i, m in enumerate(msgs))


# --------------------------------------------------------------------------- primitives
def test_crc_check_value_and_bitwise_reference_agree():
    # the catalogued check value of CRC-16/CCITT-FALSE
    assert crc16_ccitt(b'123456789') == 0x29B1
    assert crc16_ccitt(b'') == 0xFFFF


@SETTINGS
@given(st.binary(max_size=64))
def test_crc_table_matches_bitwise(data):
    assert crc16_ccitt(data) == crc16_ccitt_bitwise(data)


@pytest.mark.parametrize('raw, encoded', [
    (b'\x00', b'\x01\x01'),
    (b'\x00\x00', b'\x01\x01\x01'),
    (b'\x11\x22\x00\x33', b'\x03\x11\x22\x02\x33'),
    (b'\x11\x22\x33\x44', b'\x05\x11\x22\x33\x44'),
    (b'\x11\x00\x00\x00', b'\x02\x11\x01\x01\x01'),
])
def test_cobs_known_vectors(raw, encoded):
    # vectors from the COBS paper / Wikipedia examples
    assert cobs_encode(raw) == encoded
    assert cobs_decode(encoded) == raw


@SETTINGS
@given(st.binary(max_size=600))
def test_cobs_round_trip_and_zero_free(data):
    enc = cobs_encode(data)
    assert 0 not in enc
    assert len(enc) <= len(data) + 1 + len(data) // 254
    assert cobs_decode(enc) == data


@pytest.mark.parametrize('bad', [b'', b'\x05\x11', b'\x02\x00', b'\x00'])
def test_cobs_rejects_invalid(bad):
    with pytest.raises(CobsError):
        cobs_decode(bad)


# --------------------------------------------------------------------------- messages
@pytest.mark.parametrize('msg', EXAMPLES, ids=lambda m: type(m).__name__)
def test_round_trip_every_message(msg):
    wire = p.encode(msg, 200)
    assert wire[-1] == 0 and 0 not in wire[:-1]
    assert len(wire) == p.wire_size(type(msg)) <= p.MAX_WIRE_FRAME
    frames = p.StreamDecoder().feed(wire)
    assert frames == [p.Frame(200, msg)]


def test_every_message_type_fits_one_radio_payload():
    sizes = {cls.__name__: p.wire_size(cls) for cls in p.MESSAGES.values()}
    assert max(sizes.values()) <= 32
    assert sizes['Telemetry'] == 31 and sizes['Command'] == 16


def test_ir_packing_layout_is_little_endian_bitstream():
    packed = p.pack_ir((1, 0, 0, 0, 0, 0, 0, 0x3FF))
    assert packed == b'\x01' + b'\x00' * 7 + b'\xC0\xFF'    # bits 70..79 set
    assert p.unpack_ir(packed) == (1, 0, 0, 0, 0, 0, 0, 0x3FF)


@pytest.mark.parametrize('msg, field', [
    (p.Command(flags=256, rate_r_msps=0, rate_l_msps=0), 'flags'),
    (p.Command(flags=1, rate_r_msps=2 ** 31, rate_l_msps=0), 'rate_r_msps'),
    (p.Heartbeat(host_time_ms=-1), 'host_time_ms'),
    (p.Telemetry(0, 0, 0, 0, 0, 0, ir_adc=(1024,) + (0,) * 7), 'ir_adc[0]'),
    (p.Command(flags=1, rate_r_msps=1.5, rate_l_msps=0), 'rate_r_msps'),
])
def test_out_of_range_fields_are_named(msg, field):
    with pytest.raises(p.ProtocolError, match=field.replace('[', r'\[')):
        p.encode(msg, 0)


def test_decoder_counts_each_kind_of_bad_frame():
    dec = p.StreamDecoder()
    good = p.encode(EXAMPLES[1], 5)
    corrupt = bytearray(good)
    corrupt[4] ^= 0x10                                   # payload bit -> CRC error
    packet = bytearray(p.encode_packet(EXAMPLES[1], 5))
    packet[0] = 9                                        # another protocol version
    packet[-2:] = p.crc16_ccitt(bytes(packet[:-2])).to_bytes(2, 'little')
    wrong_version = cobs_encode(bytes(packet)) + b'\x00'
    unknown = bytearray(p.encode_packet(EXAMPLES[1], 5))
    unknown[1] = 0x7E
    unknown[-2:] = p.crc16_ccitt(bytes(unknown[:-2])).to_bytes(2, 'little')
    frames = dec.feed(bytes(corrupt) + wrong_version + cobs_encode(bytes(unknown)) + b'\x00'
                      + b'\x07' * 40 + b'\x00' + good)
    assert frames == [p.Frame(5, EXAMPLES[1])]
    s = dec.stats
    assert (s.crc_errors, s.version_errors, s.malformed, s.overlong) == (1, 1, 1, 1)
    assert s.frames_ok == 1 and s.resyncs == 1


def test_decoder_is_incremental_byte_by_byte():
    data = stream(EXAMPLES)
    dec = p.StreamDecoder()
    frames = []
    for b in data:
        frames += dec.feed(bytes([b]))
    assert [f.msg for f in frames] == EXAMPLES


def test_seq_counter_counts_gaps_across_wrap():
    sc = p.SeqCounter()
    for seq in (250, 251, 255, 0, 3, 3, 2):
        sc.update(seq)
    assert sc.lost == 3 + 2 and sc.duplicates == 2
    assert p.seq_newer(0, 255) and not p.seq_newer(5, 5) and not p.seq_newer(4, 5)


# --------------------------------------------------------------------------- hostile input
messages = st.sampled_from(EXAMPLES)


@SETTINGS
@given(st.binary(max_size=400))
def test_random_bytes_never_yield_an_invalid_frame(data):
    dec = p.StreamDecoder()
    for frame in dec.feed(data):
        # whatever came out must re-encode to a block present in the input: i.e. it was a
        # complete, CRC-valid frame and not something the decoder made up
        assert p.encode(frame.msg, frame.seq)[:-1] in data
    s = dec.stats
    assert s.bytes_in == len(data)


@SETTINGS
@given(st.lists(messages, min_size=1, max_size=8), st.data())
def test_bit_flips_never_yield_a_frame_that_was_not_sent(msgs, data):
    wire = bytearray(stream(msgs))
    n_flips = data.draw(st.integers(1, 3))
    for _ in range(n_flips):
        bit = data.draw(st.integers(0, len(wire) * 8 - 1))
        wire[bit // 8] ^= 1 << (bit % 8)
    sent = {(i & 0xFF, m) for i, m in enumerate(msgs)}
    dec = p.StreamDecoder()
    frames = dec.feed(bytes(wire) + b'\x00')
    for f in frames:
        assert (f.seq, f.msg) in sent
    # every flip hits at most two frames (its own, and the next one if it hit a delimiter)
    assert len(frames) >= len(msgs) - 2 * n_flips
    assert dec.stats.frames_ok == len(frames)


@SETTINGS
@given(st.lists(messages, min_size=1, max_size=6), st.data())
def test_truncated_frames_are_dropped_and_the_next_one_decoded(msgs, data):
    frames_wire = [p.encode(m, i) for i, m in enumerate(msgs)]
    k = data.draw(st.integers(0, len(msgs) - 1))
    cut = data.draw(st.integers(1, len(frames_wire[k]) - 2))
    frames_wire[k] = frames_wire[k][:cut] + b'\x00'      # the rest was lost on the way
    dec = p.StreamDecoder()
    out = dec.feed(b''.join(frames_wire))
    assert [f.seq for f in out] == [i for i in range(len(msgs)) if i != k]
    assert dec.stats.frames_bad == 1


@SETTINGS
@given(st.lists(messages, min_size=1, max_size=6), st.binary(max_size=120),
       st.lists(st.integers(1, 12), max_size=6))
def test_resync_after_garbage_and_arbitrary_chunking(msgs, garbage, cuts):
    wire = garbage + stream(msgs)
    dec = p.StreamDecoder()
    out = []
    pos = 0
    for c in cuts:
        out += dec.feed(wire[pos:pos + c])
        pos += c
    out += dec.feed(wire[pos:])
    got = [(f.seq, f.msg) for f in out]
    expected = [(i, m) for i, m in enumerate(msgs)]
    # garbage without a trailing delimiter swallows at most the first frame
    assert got == expected or got == expected[1:]
    if len(msgs) > 1:
        assert got[-1] == expected[-1]


@SETTINGS
@given(st.lists(st.lists(messages, min_size=1, max_size=4), min_size=2, max_size=4))
def test_concatenated_streams_decode_to_the_concatenation(groups):
    wire = b''.join(stream(g, 10 * i) for i, g in enumerate(groups))
    out = p.StreamDecoder().feed(wire)
    assert [f.msg for f in out] == [m for g in groups for m in g]


# --------------------------------------------------------------------------- the MCU side
def make_core(**kwargs):
    import numpy as np

    from chaos_patrol.link.emulator import EmulatorConfig, McuCore
    from chaos_patrol.robot import DiffDriveSim, RobotParams
    return McuCore(EmulatorConfig(**kwargs), DiffDriveSim(RobotParams(),
                                                          np.random.default_rng(0)))


def test_mcu_watchdog_stops_the_motors_in_time():
    core = make_core(watchdog_s=0.25, sim_dt_s=0.002)
    core.advance(0.0)
    core.receive(p.encode(p.Command(1, 300_000, 300_000), 1), 0.0)
    core.advance(0.24)
    assert core.enabled and not core.watchdog_trips
    frames = core.advance(0.30)
    last, trip = core.watchdog_trips[0]
    assert 0.25 < trip - last <= 0.252 and not core.enabled and core.rate_msps == (0, 0)
    fault = [f for f in p.StreamDecoder().feed(b''.join(frames))
             if isinstance(f.msg, p.FaultReport)]
    assert fault and fault[0].msg.code == p.FaultCode.WATCHDOG
    core.receive(p.encode(p.Command(1, 1000, 1000), 2), 0.31)   # a fresh command revives it
    assert core.enabled and not core.status() & p.Status.WATCHDOG


def test_mcu_rejects_stale_sequence_numbers_and_clips_rates():
    core = make_core()
    core.advance(0.0)
    core.receive(p.encode(p.Command(1, 1000, 1000), 10), 0.0)
    core.receive(p.encode(p.Command(1, 9000, 9000), 10), 0.01)     # duplicate
    core.receive(p.encode(p.Command(1, 9000, 9000), 5), 0.02)      # older
    assert core.rate_msps == (1000, 1000) and core.stale_commands == 2
    core.receive(p.encode(p.Command(1, 10 ** 9, -10 ** 9), 11), 0.03)
    lim = core.max_step_rate * 1000
    assert core.rate_msps == (lim, -lim) and core.status() & p.Status.RATE_LIMITED
    # HELLO: new session, motors off, any sequence number accepted next
    replies = core.receive(p.encode(p.Hello(77, 200, 50), 0), 0.04)
    info = p.StreamDecoder().feed(b''.join(replies))[0].msg
    assert isinstance(info, p.RobotInfo) and info.nonce == 77 and info.watchdog_ms == 200
    assert not core.enabled and core.watchdog_s == 0.2
    core.receive(p.encode(p.Command(1, 500, 500), 3), 0.05)
    assert core.rate_msps == (500, 500)


@SETTINGS
@given(st.lists(st.tuples(st.integers(0, 1), st.integers(-10 ** 6, 10 ** 6),
                          st.integers(-10 ** 6, 10 ** 6)), min_size=1, max_size=6),
       st.binary(max_size=60), st.data())
def test_mcu_only_executes_commands_that_were_sent(cmds, garbage, data):
    sent = {}
    wire = bytearray(garbage)
    for i, (flags, r, l) in enumerate(cmds):
        wire += p.encode(p.Command(flags, r, l), i + 1)
        sent[i + 1] = (flags, r, l)
    for _ in range(data.draw(st.integers(0, 3))):
        bit = data.draw(st.integers(0, len(wire) * 8 - 1))
        wire[bit // 8] ^= 1 << (bit % 8)
    core = make_core()
    core.advance(0.0)
    core.receive(bytes(wire), 0.0)
    for ex in core.executed:
        assert sent.get(ex.seq) == (ex.flags, ex.rate_r_msps, ex.rate_l_msps)


def test_uart_resampling_models_baud_mismatch():
    from chaos_patrol.link.emulator import uart_resample
    data = p.encode(EXAMPLES[1], 3) * 3
    assert uart_resample(data, 9600, 9600) == data
    assert uart_resample(data, 9600, 9600 * 1.015) == data    # within UART tolerance
    wrong = uart_resample(data, 9600, 19200)
    assert wrong != data and p.StreamDecoder().feed(wrong) == []
    assert p.StreamDecoder().feed(uart_resample(data, 19200, 9600)) == []
