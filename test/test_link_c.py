"""firmware/core in C against the published vectors and byte for byte against the Python.

The C core is compiled with the host's cc (``-std=c99 -Wall -Wextra -Werror -O2``) together
with test/c/link_driver.c, a line-oriented driver; one driver process answers every test of
the module. The MCU endpoint runs twice on the same inputs, in C and as
:class:`chaos_patrol.link.mcu.McuLink`, and every frame either sends must be identical.
"""

import shutil
import subprocess
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from chaos_patrol.link import protocol as p
from chaos_patrol.link.cobs import cobs_encode
from chaos_patrol.link.crypto import DIR_H2M, Ccm, key_check
from chaos_patrol.link.hostlink import HostLink, SessionRequest
from chaos_patrol.link.mcu import McuLink, RobotConstants
from test_protocol import (AES_VECTOR, CCM_VECTORS, COMMAND_KAT, COUNTER_EDGES, HKDF_VECTORS,
                           KEY, SHA256_VECTORS, _keys)

ROOT = Path(__file__).resolve().parent.parent
CORE = ROOT / 'firmware' / 'core'
CFLAGS = ['-std=c99', '-Wall', '-Wextra', '-Werror', '-O2']
ROBOT = RobotConstants(steps_per_rev=200, microsteps=8, wheel_radius_10um=3300,
                       half_track_10um=9000, gyro_lsb_urads=1000, max_step_rate=3056,
                       max_step_accel_10=1019, fw_major=2, fw_minor=0)
REQUEST = SessionRequest(250, 67, 3000, 1000)


def hx(data: bytes) -> str:
    return data.hex() if data else '-'


class Driver:
    """The compiled C driver: one command line in, result lines and queued frames out."""

    def __init__(self, exe: Path) -> None:
        self.proc = subprocess.Popen([str(exe)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     text=True, bufsize=1)

    def ask(self, line: str) -> tuple[list[str], list[bytes]]:
        self.proc.stdin.write(line + '\n')
        self.proc.stdin.flush()
        result, frames = [], []
        while True:
            out = self.proc.stdout.readline()
            assert out, f'the C driver died on {line!r}'
            out = out.strip()
            if out == '.':
                return result, frames
            if out.startswith('tx '):
                frames.append(bytes.fromhex(out[3:]))
            else:
                result.append(out)

    def one(self, line: str) -> str:
        result, _ = self.ask(line)
        assert len(result) == 1, result
        return result[0]

    def close(self) -> None:
        self.proc.stdin.close()
        self.proc.wait(timeout=5)


@pytest.fixture(scope='module')
def driver(tmp_path_factory):
    cc = shutil.which('cc') or shutil.which('gcc')
    if cc is None:
        pytest.skip('no C compiler (install gcc) to test firmware/core')
    exe = tmp_path_factory.mktemp('link_c') / 'link_driver'
    sources = sorted(str(s) for s in CORE.glob('*.c')) + [str(ROOT / 'test/c/link_driver.c')]
    subprocess.run([cc, *CFLAGS, f'-I{CORE}', *sources, '-o', str(exe)], check=True)
    d = Driver(exe)
    yield d
    d.close()


# ------------------------------------------------------------------ published vectors
def test_aes128_fips197(driver):
    key, pt, ct = AES_VECTOR
    assert driver.one(f'aes {key} {pt}') == ct


@pytest.mark.parametrize('msg, digest', SHA256_VECTORS)
def test_sha256_fips180(driver, msg, digest):
    assert driver.one(f'sha256 {hx(msg)}') == digest


def test_sha256_across_block_boundaries_matches_python(driver):
    import hashlib
    for n in (55, 56, 63, 64, 65, 119, 120, 200):
        data = bytes(range(n))
        assert driver.one(f'sha256 {hx(data)}') == hashlib.sha256(data).hexdigest()


@pytest.mark.parametrize('ikm, salt, info, length, okm', HKDF_VECTORS)
def test_hkdf_rfc5869(driver, ikm, salt, info, length, okm):
    assert driver.one(f'hkdf {hx(ikm)} {hx(salt)} {hx(info)} {length}') == okm


@pytest.mark.parametrize('name, key, nonce, aad, pt, m, out', CCM_VECTORS,
                         ids=[v[0] for v in CCM_VECTORS])
def test_ccm_rfc3610_and_sp800_38c(driver, name, key, nonce, aad, pt, m, out):
    assert driver.one(f'ccm_seal {key} {nonce} {aad} {pt} {m}') == out
    assert driver.one(f'ccm_open {key} {nonce} {aad} {out} {m}') == pt
    for i in (0, len(out) // 2 - 1):                  # a flipped ciphertext or tag byte
        bad = bytearray(bytes.fromhex(out))
        bad[i] ^= 0x40
        assert driver.one(f'ccm_open {key} {nonce} {aad} {bad.hex()} {m}') == 'FAIL'


def test_key_check_matches_python(driver):
    assert driver.one(f'keycheck {KEY.hex()}') == key_check(KEY).hex()


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(st.binary(min_size=1, max_size=30))
def test_cobs_matches_python(driver, data):
    enc = cobs_encode(data)
    assert driver.one(f'cobs_enc {data.hex()}') == enc.hex()
    assert driver.one(f'cobs_dec {enc.hex()}') == data.hex()


# ------------------------------------------------------------------ the MCU endpoint twice
class Twins:
    """The C endpoint and McuLink fed the same bytes; every output compared."""

    def __init__(self, driver, host_key=KEY, mcu_key=KEY, boot=0x01020304, entropy=0xBEEF):
        self.c = driver
        self.py = McuLink(mcu_key, boot, ROBOT)
        r = ROBOT
        key = mcu_key.hex() if mcu_key is not None else '-'
        self.c.ask(f'init {key} {boot} {r.steps_per_rev} {r.microsteps} '
                   f'{r.wheel_radius_10um} {r.half_track_10um} {r.gyro_lsb_urads} '
                   f'{r.max_step_rate} {r.max_step_accel_10} {r.fw_major} {r.fw_minor}')
        self.c.ask(f'entropy {entropy}')
        self.py.add_entropy(entropy)
        nonces = iter(bytes([0x10 + i]) * 8 for i in range(1000))
        self.host = HostLink(host_key, REQUEST, lambda n: next(nonces))
        self.decoder = p.StreamDecoder(p.TO_HOST)
        self.ms = 1000
        self.frames = 0

    def check_state(self):
        py = self.py
        c = py.counters
        want = (f'{int(py.enabled)} {py.rate_msps[0]} {py.rate_msps[1]} {int(py.refused)} '
                f'{int(py.watchdog_tripped)} {py.faults_active} {min(c.rx_ok, 65535)} '
                f'{c.rx_auth} {c.rx_replay} {c.cmd_late} {c.cmd_bad} {c.hellos} {c.sessions} '
                f'{c.malformed} {py.status()}')
        assert self.c.one('state') == want

    def _compare(self, c_frames, py_frames):
        assert [f.hex() for f in c_frames] == [f.hex() for f in py_frames]
        self.frames += len(py_frames)
        self.check_state()
        return py_frames

    def rx(self, data: bytes, to_host: bool = True):
        """Both MCUs receive ``data``; their answers must agree and go to the host."""
        _, c_frames = self.c.ask(f'rx {hx(data)} {self.ms}')
        frames = self._compare(c_frames, self.py.receive(data, self.ms))
        if to_host:
            for f in frames:
                for pk in self.decoder.feed(f):
                    replies, _ = self.host.receive(pk, self.ms / 1000)
                    for r in replies:
                        self.rx(r)
        return frames

    def poll(self):
        _, c_frames = self.c.ask(f'poll {self.ms}')
        return self._compare(c_frames, self.py.poll(self.ms))

    def telemetry(self, sr, sl, gyro, bits, ir):
        res, _ = self.c.ask(f'due {self.ms}')
        assert res == [str(int(self.py.telemetry_due(self.ms)))]
        _, c_frames = self.c.ask(f'tel {self.ms} {sr} {sl} {gyro} {bits} '
                                 + ' '.join(map(str, ir)))
        return self._compare(c_frames, self.py.telemetry(self.ms, sr, sl, gyro, bits, ir))

    def handshake(self):
        self.ms += 200
        self.rx(self.host.hello(self.ms / 1000))
        return self.host.up

    def command(self, r, left=None, flags=1, dt_ms=50):
        self.ms += dt_ms
        wire, _ = self.host.command(flags, r, r if left is None else left, self.ms / 1000)
        self.rx(wire)
        return wire

    def raw_command(self, msg, ctr):
        hl = self.host
        return p.to_wire(p.seal(msg, ctr, hl._h2m, hl._keys.iv, DIR_H2M))


@pytest.fixture
def twins(driver):
    return Twins(driver)


def test_command_known_answer_from_c_keys(driver):
    """The documented COMMAND frame, rebuilt from the C core's own AES-CCM."""
    keys = _keys()
    body = p.Command(1, 1118907, 424413, 123456).pack()
    head = p.header(p.MsgType.COMMAND, 7)
    nonce = bytes((DIR_H2M,)) + (7).to_bytes(4, 'little') + keys.iv
    sealed = driver.one(f'ccm_seal {keys.k_h2m.hex()} {nonce.hex()} {head.hex()} '
                        f'{body.hex()} 4')
    wire = cobs_encode(head + bytes.fromhex(sealed)) + b'\x00'
    assert wire.hex() == COMMAND_KAT
    assert Ccm(keys.k_h2m).seal(nonce, body, head).hex() == sealed


def test_whole_session_is_byte_identical(twins):
    t = twins
    assert t.handshake() and t.frames == 2                # CHALLENGE, ROBOT_INFO
    for i in range(10):
        t.command(1000 * i, -500 * i)
    t.ms += 30
    t.rx(t.host.heartbeat(t.ms / 1000))
    for ms in range(0, 140, 10):
        t.ms += 10
        t.poll()
        t.telemetry(-5 + ms * 100, 2 ** 23 - 1 - ms, -32768 + ms, 0xE0,
                    [0, 1023, 512, 1, 1022, 77, 300, ms])
    t.ms += 300                                           # silence: the watchdog trips
    assert len(t.poll()) == 1 and t.py.watchdog_tripped
    t.command(2000, flags=3)                              # CLEAR_FAULTS
    assert t.frames > 15


def test_refusals_and_faults_are_byte_identical(twins):
    t = twins
    assert t.handshake()
    t.command(1000)
    t.command(3_000_001)                                  # rate above the session limit
    t.command(1000)
    ctr = t.host._tx_ctr
    t.host._tx_ctr += 3
    t.rx(t.raw_command(p.Command(1, 10, 10, (t.ms + 300) & 0xFFFFFFFF), ctr))   # too far
    t.rx(t.raw_command(p.Command(0x80, 10, 10, (t.ms + 50) & 0xFFFFFFFF), ctr + 1))  # flags
    t.rx(t.raw_command(p.Command(1, 10, 10, (t.ms - 1) & 0xFFFFFFFF), ctr + 2))  # late
    assert t.py.counters.cmd_bad == 3 and t.py.counters.cmd_late == 1
    t.ms += 5
    for code in (2, 5, 5, 9):                             # board faults, each reported once
        _, c_frames = t.c.ask(f'fault {code} -{code}')
        t._compare(c_frames, t.py.raise_fault(code, -code))
    assert t.py.fault_counts[5] == 1


def test_hello_replay_wrong_key_and_bad_config_are_byte_identical(driver):
    t = Twins(driver)
    assert t.handshake()
    t.command(1000)
    t.ms += 200
    t.rx(t.host.hello(t.ms / 1000), to_host=False)        # motors running: not acted on
    assert t.frames == 2 and t.py.counters.rx_replay == 1
    t = Twins(driver)
    assert t.handshake()
    t.command(0, flags=0)
    t.ms += 20
    t.rx(t.host.hello(t.ms / 1000), to_host=False)        # within 100 ms of the last HELLO
    hello = t.host.hello(t.ms / 1000)
    t.ms += 200
    t.rx(hello, to_host=False)                            # CHALLENGE, session kept
    t.rx(hello, to_host=False)                            # replay right after: dropped
    assert t.py.session is not None and t.py.counters.hellos == 2
    t.host.request = SessionRequest(301, 67, 3000, 1000)  # out of bounds: FAULT(BAD_CONFIG)
    assert not t.handshake() and 'watchdog_ms' in t.host.problem
    t = Twins(driver, mcu_key=bytes(range(1, 33)))        # another key: AUTH_FAIL, 2 per s
    for _ in range(6):
        t.ms += 150
        t.rx(t.host.hello(t.ms / 1000))
    assert not t.host.up and t.host.counters.auth_fail_notices == 2
    t = Twins(driver, mcu_key=None)                       # unprovisioned
    assert not t.handshake()


def test_garbage_and_framing_errors_are_counted_alike(twins):
    t = twins
    assert t.handshake()
    t.rx(b'\x07' * 40 + b'\x00')                          # overlong
    t.rx(b'\x05\x11\x00')                                 # bad COBS
    wire = t.command(1000)
    t.rx(wire[:5] + b'\x00')                              # truncated
    t.rx(cobs_encode(b'\x01' + wire[1:4]) + b'\x00')      # another version
    t.rx(b'\x00\x00\x00')                                 # flushes
    assert t.py.counters.malformed == 4


@pytest.mark.parametrize('last, ctr16, expected', COUNTER_EDGES[:8])
def test_counter_window_edges_match(twins, last, ctr16, expected):
    t = twins
    assert t.handshake()

    def send(counter):
        t.rx(t.raw_command(p.Command(1, 5, 5, (t.ms + 50) & 0xFFFFFFFF), counter))
    c = 0
    while c < last:                     # fast-forward both MCUs, gaps within the window
        c = min(c + 32767, last)
        send(c)
    assert t.py.session.rx_last == last
    executed = []
    t.py.on_execute = lambda msg, ctr, now: executed.append(ctr)
    send(expected if expected is not None else (last & ~0xFFFF) | ctr16)
    assert executed == ([] if expected is None else [expected])
