"""The simavr harness (firmware/sim) against its own test firmware (firmware/sim/test):
every model checked through the real AVR peripherals, against the datasheets' numbers."""

import math
import time

import numpy as np
import pytest

from chaos_patrol.ranging import sharp_voltage
from firmware.sim.client import BUILD_DIR, Harness, HarnessError, step_jitter, step_rate
from simavr_support import LineSerial, require_avr_tools

BYTE_S = 10 / 9600          # 8N1 at 9600 baud


@pytest.fixture(scope='module')
def binary():
    return require_avr_tools()


@pytest.fixture
def base(binary):
    # paused until the port is open: pyserial flushes its input when it opens it
    sim = Harness(BUILD_DIR / 'simtest_base.elf', binary=binary, paused=True)
    line = LineSerial(sim.port)
    sim.resume()
    assert line.readline() == 'hello'
    yield sim, line
    line.close()
    sim.close()


@pytest.fixture
def pair(binary):
    sim = Harness(BUILD_DIR / 'simtest_base.elf', BUILD_DIR / 'simtest_dongle.elf',
                  binary=binary, seed=7, paused=True)
    line = LineSerial(sim.port)
    sim.resume()
    assert line.readline() == 'hello'
    yield sim, line
    line.close()
    sim.close()


def test_uart_runs_at_the_real_byte_timing(base):
    sim, line = base
    text = 'e ' + 'x' * 75
    t0 = sim.time()
    assert line.ask(text) == text
    elapsed = sim.time() - t0
    # 78 bytes in, 78 bytes out, each 10 bit times at 9600 baud, in simulated time
    assert elapsed >= 2 * 78 * BYTE_S
    assert abs(sim.stats()['uart_baud'] - 16e6 / 16 / 104) < 1.0   # UBRR 103: 9615.4 baud


def test_throttle_keeps_simulated_time_at_wall_clock(base):
    sim, _ = base
    w0, s0 = time.monotonic(), sim.time()
    for _ in range(10):
        time.sleep(0.05)
        # never ahead of the wall clock (it may lag on a loaded machine)
        assert sim.time() - s0 <= time.monotonic() - w0 + 0.005
    # paused, then stepped as fast as it goes, then resumed: the wall clock restarts there
    sim.pause()
    s1 = sim.run_for(0.5)
    assert s1 == pytest.approx(sim.time(), abs=1e-4)
    sim.resume()
    w1 = time.monotonic()
    time.sleep(0.3)
    advanced = sim.time() - s1
    assert 0.0 < advanced <= time.monotonic() - w1 + 0.005


def test_adc_gives_the_sharp_voltages(base):
    sim, line = base
    distances = [0.10, 0.15, 0.22, 0.30, 0.41, 0.55, 0.65, 0.80]
    sim.set_distances(distances)
    for ch, d in enumerate(distances):
        expected = math.floor(sharp_voltage(d) / 5.0 * 1024)       # AVCC = 5 V, 10 bit
        reading = int(line.ask(f'a {ch}').split()[2])
        assert abs(reading - expected) <= 1, (ch, d, reading, expected)


@pytest.mark.parametrize('fs, lsb_per_dps', [(0, 131.0), (1, 65.5), (2, 32.8), (3, 16.4)])
def test_mpu6050_answers_with_the_yaw_rate(base, fs, lsb_per_dps):
    sim, line = base
    for rate in (0.5, -1.2):
        sim.set_yaw_rate(rate)
        who, raw = (int(x) for x in line.ask(f'g {fs}').split()[1:])
        assert who == 0x68
        assert raw == round(math.degrees(rate) * lsb_per_dps)       # + counter-clockwise


def test_step_edges_counted_per_direction_with_exact_timing(base):
    sim, line = base
    sim.edges()
    # CTC at clk/8, toggle every 1000 counts: a STEP period of 1 ms on both wheels
    assert line.ask('s 999 1 0') == 's'
    start = sim.steps()
    time.sleep(0.5)
    assert line.ask('s 0 1 0') == 's'
    stop = sim.steps()
    edges = sim.edges()
    right, left = edges[edges['wheel'] == 0], edges[edges['wheel'] == 1]
    assert np.all(right['dir'] == 1) and np.all(left['dir'] == 0)
    assert np.all(edges['en'] == 1)
    n = stop.right_forward - start.right_forward
    assert n >= 300 and stop.left_backward - start.left_backward == n
    assert stop.right_backward == stop.left_forward == 0
    assert stop.right_disabled == stop.left_disabled == 0
    t0, t1 = right['t'][0], right['t'][-1]
    assert step_rate(edges, 0, t0, t1 + 1e-9) == pytest.approx(1000.0, rel=1e-6)
    assert step_rate(edges, 1, t0, t1 + 1e-9) == pytest.approx(-1000.0, rel=1e-6)
    jitter = step_jitter(right, 0)
    assert jitter['period_s'] == pytest.approx(1e-3, rel=1e-6)
    assert jitter['peak_s'] < 0.5e-6           # hardware toggling: only the cycle grid
    time.sleep(0.05)
    assert sim.steps().right_forward == stop.right_forward


def test_radio_relays_acks_retransmits_and_injections(pair):
    sim, line = pair
    assert line.ask('r 5') == 'r 5 76'                      # RF_CH written over SPI
    assert line.ask('x 0102030405') == 'x ok 0'
    answer = ''
    for _ in range(50):                                   # the base echoes each byte + 1
        answer = line.ask('p')
        if '0203040506' in answer:
            break
    assert answer.startswith('p 0203040506')
    log = sim.airlog()
    assert (log[0][1], log[0][2]) == ('dongle', bytes([1, 2, 3, 4, 5]))
    assert any(who == 'base' and data == bytes([2, 3, 4, 5, 6]) for _, who, data in log)

    sim.set_air(loss=1.0)
    assert line.ask('x 0a0b') == f'x max_rt {0x15}'          # PLOS_CNT 1, ARC_CNT 5
    assert len(sim.airlog()) == 6                           # 1 + ARC 5 retransmits

    sim.set_air(loss=0.0)
    sim.inject('dongle', bytes.fromhex('99887766'))
    for _ in range(50):
        answer = line.ask('p')
        if answer.startswith('p 99887766'):
            break
    assert answer.startswith('p 99887766')
    irqs = int(answer.split('irq=')[1])
    assert irqs >= 3                                         # the IRQ pin reached INT0


def test_radio_loss_is_recovered_by_retransmits(pair):
    sim, line = pair
    sim.set_air(loss=0.25)
    results = [line.ask(f'x {i:02x}') for i in range(20)]
    stats = sim.stats()
    # each attempt needs data and ack through: P(fail one) = 1 - 0.75^2; 6 attempts
    assert sum(r.startswith('x ok') for r in results) >= 17
    assert stats['dongle.retx'] >= 3 and stats['dongle.lost'] + stats['base.lost'] >= 3


def test_eeprom_image_and_reset(binary, tmp_path):
    image = tmp_path / 'e.bin'
    image.write_bytes(b'CPL2' + bytes(range(32)))
    with Harness(BUILD_DIR / 'simtest_base.elf', binary=binary, eeprom=image,
                 eeprom_out=tmp_path / 'out.bin', paused=True) as sim:
        line = LineSerial(sim.port)
        sim.resume()
        assert line.readline() == 'hello'
        assert sim.eeprom(0, 36) == b'CPL2' + bytes(range(32))
        sim.reset('base')
        assert line.readline() == 'hello'                    # rebooted, EEPROM kept
        assert sim.eeprom(0, 4) == b'CPL2'
        line.close()
    assert (tmp_path / 'out.bin').read_bytes()[:4] == b'CPL2'
    with pytest.raises(HarnessError):
        Harness(tmp_path / 'missing.elf', binary=binary)


def test_missing_tools_skip_on_a_desk_and_fail_under_ci(monkeypatch):
    from firmware.sim.client import tools_missing
    monkeypatch.setenv('PATH', '/nonexistent')
    assert 'avr-gcc' in tools_missing()
    monkeypatch.delenv('CI', raising=False)
    with pytest.raises(pytest.skip.Exception, match='apt-get install gcc-avr avr-libc simavr'):
        require_avr_tools()
    monkeypatch.setenv('CI', 'true')
    with pytest.raises(pytest.fail.Exception, match='missing avr-gcc'):
        require_avr_tools()
