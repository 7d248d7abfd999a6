"""Key files, key derivation, the keygen command, key sensitivity and key secrecy."""

import json
import os
import stat

import numpy as np
import pytest

from chaos_patrol import keygen, keys
from chaos_patrol.evaluation import security as sec
from chaos_patrol.evaluation import security_cli
from chaos_patrol.reference import ReferenceBuffer, SecureReference

KEY = bytes(range(100, 132))


def _write(path, data, mode=0o600):
    path.write_bytes(data)
    os.chmod(path, mode)
    return path


def _secrets(key, cfg):
    """Strings that must never appear in any output: the key and its derived values."""
    out = [key.hex(), key.hex().upper(), key.hex()[:16], repr(key)[2:-1]]
    gen = SecureReference(cfg, key)
    for stepper in gen._steppers:
        for v in stepper.x:
            out += [repr(float(v)), f'{v:.6f}', f'{v:.4f}']
    for v in gen._thresholds:
        out += [repr(float(v))]
    return [s for s in out if len(s) >= 6]


# ---------------------------------------------------------------------- key files
def test_hex_and_raw_key_files_load_the_same_key(tmp_path):
    hexfile = _write(tmp_path / 'k.hex', (KEY.hex() + '\n').encode())
    upper = _write(tmp_path / 'k.up', ('  ' + KEY.hex().upper() + '\r\n').encode())
    raw = _write(tmp_path / 'k.raw', KEY)
    assert keys.load_key(hexfile) == keys.load_key(upper) == keys.load_key(raw) == KEY


@pytest.mark.parametrize('mode', [0o640, 0o604, 0o660, 0o644, 0o610])
def test_key_readable_by_group_or_others_is_refused_unless_allowed(tmp_path, mode):
    path = _write(tmp_path / 'k', KEY.hex().encode(), mode)
    with pytest.raises(keys.KeyFileError, match='chmod 600') as err:
        keys.load_key(path)
    assert f'{mode:04o}' in str(err.value)
    assert KEY.hex() not in str(err.value)
    assert keys.load_key(path, allow_insecure_permissions=True) == KEY


@pytest.mark.parametrize('content, what', [
    (b'', 'found 0 bytes'),
    (b'00' * 31, '64 hex digits'),
    (b'zz' * 32, '64 hex digits'),
    (b'00' * 33, '64 hex digits'),
    (bytes(range(31)), 'found 31 bytes'),
    (bytes(range(33)), 'found 33 bytes'),
])
def test_malformed_key_files_are_refused_without_echoing_the_content(tmp_path, content, what):
    path = _write(tmp_path / 'k', content)
    with pytest.raises(keys.KeyFileError, match=what) as err:
        keys.load_key(path)
    assert str(path) in str(err.value)
    if len(content) >= 6:
        assert content.hex() not in str(err.value)
        assert content.decode('latin-1') not in str(err.value)


def test_missing_file_and_directory_are_refused(tmp_path):
    with pytest.raises(keys.KeyFileError, match='cannot access'):
        keys.load_key(tmp_path / 'nope')
    with pytest.raises(keys.KeyFileError, match='not a regular file'):
        keys.load_key(tmp_path)


# ---------------------------------------------------------------------- keygen
def test_keygen_creates_a_private_key_file_and_never_prints_it(tmp_path, capsys):
    path = tmp_path / 'key'
    assert keygen.main([str(path)]) == 0
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    key = keys.load_key(path)
    assert len(key) == 32
    text = path.read_text()
    assert text == key.hex() + '\n'
    out = capsys.readouterr()
    assert key.hex() not in out.out + out.err
    # a second run refuses to overwrite; --force replaces the key
    assert keygen.main([str(path)]) == 1
    assert 'already exists' in capsys.readouterr().err
    assert keys.load_key(path) == key
    os.chmod(path, 0o644)
    assert keygen.main([str(path), '--force']) == 0
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert keys.load_key(path) != key


def test_readme_keygen_command_works_on_a_fresh_home(tmp_path, monkeypatch, capsys):
    """Found 9: ``chaos_patrol_keygen ~/.config/chaos_patrol/patrol.key`` (the README's command)
    failed when the folder did not exist, and ``~`` was not expanded in ``key_file``."""
    monkeypatch.setenv('HOME', str(tmp_path))
    assert keygen.main(['~/.config/chaos_patrol/patrol.key']) == 0
    path = tmp_path / '.config' / 'chaos_patrol' / 'patrol.key'
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert stat.S_IMODE(path.parent.stat().st_mode) == 0o700
    assert keys.load_key('~/.config/chaos_patrol/patrol.key') == keys.load_key(path)


def test_keygen_does_not_follow_a_symbolic_link(tmp_path, capsys):
    target = _write(tmp_path / 'target', b'keep me', 0o644)
    link = tmp_path / 'link'
    link.symlink_to(target)
    assert keygen.main([str(link)]) == 1
    assert keygen.main([str(link), '--force']) == 1
    assert target.read_bytes() == b'keep me'
    capsys.readouterr()


def test_keygen_keys_are_fresh(tmp_path):
    for name in 'ab':
        keys.write_new_key(tmp_path / name)
    assert keys.load_key(tmp_path / 'a') != keys.load_key(tmp_path / 'b')


# ---------------------------------------------------------------------- derivation
def test_hkdf_matches_rfc5869_test_case_1():
    okm = keys.hkdf(bytes([0x0b] * 22), bytes(range(0xf0, 0xfa)), 42, salt=bytes(range(13)))
    assert okm.hex() == ('3cb25f25faacd57a90434f64d0362f2a2d2d0a90cf1a5a4c5db02d56ecc4c5bf'
                         '34007208d5b887185865')


def test_derived_values_depend_on_key_label_and_epoch():
    u = keys.derive_uniform(KEY, 'ic/0', 5)
    assert np.all((u >= 0) & (u < 1))
    np.testing.assert_array_equal(u, keys.derive_uniform(KEY, 'ic/0', 5))
    assert not np.allclose(u, keys.derive_uniform(KEY, 'ic/1', 5))
    assert not np.allclose(u, keys.derive_uniform(keys.epoch_key(KEY, 1), 'ic/0', 5))
    assert keys.epoch_key(KEY, 0) == KEY
    epochs = {keys.epoch_key(KEY, e) for e in range(50)}
    assert len(epochs) == 50 and all(len(k) == 32 for k in epochs)
    with pytest.raises(ValueError):
        keys.epoch_key(KEY, -1)
    perm = keys.derive_permutation(KEY, 'table', 7)
    assert sorted(perm) == list(range(7))


def test_derived_thresholds_stay_increasing_and_inside_their_safe_ranges():
    base = np.array([-10.0, 0.0, 10.0])
    low, high = -20.0, 20.0
    seen = []
    for i in range(200):
        key = i.to_bytes(32, 'big')
        th = keys.derive_thresholds(key, 'thresholds', base, 0.25, low, high)
        assert np.all(np.diff(th) > 0)
        # each moves at most a quarter of the gap on its side: gaps are all 10 here
        assert np.all(np.abs(th - base) <= 2.5 + 1e-12)
        assert th[0] > low and th[-1] < high
        seen.append(th)
    spread = np.ptp(np.array(seen), axis=0)
    assert np.all(spread > 4.0)                          # the key really moves them
    with pytest.raises(ValueError):
        keys.derive_thresholds(KEY, 't', base, 0.5, low, high)


def test_derived_initial_state_stays_within_the_spread():
    x0 = np.array([1.0, 2.0, 3.0])
    low, high = np.array([-10.0, -10.0, 0.0]), np.array([10.0, 10.0, 40.0])
    for i in range(50):
        x, burn = keys.derive_initial_state(i.to_bytes(32, 'big'), 'ic', x0, low, high, 0.2)
        assert np.all(np.abs(x - x0) <= 0.1 * (high - low))
        assert 0.0 <= burn < 1.0


# ---------------------------------------------------------------------- the generator
@pytest.fixture(scope='module')
def patrol_cfg():
    return sec.secure_patrol_reference()


def test_same_key_same_path_other_key_other_path(patrol_cfg):
    _, a1, m1 = SecureReference(patrol_cfg, KEY).trajectory(60.0)
    _, a2, m2 = SecureReference(patrol_cfg, KEY).trajectory(60.0)
    _, b, _ = SecureReference(patrol_cfg, bytes(32)).trajectory(60.0)
    np.testing.assert_array_equal(a1, a2)
    np.testing.assert_array_equal(m1, m2)
    assert np.max(np.hypot(*(a1 - b).T)) > 2.5


@pytest.mark.parametrize('bit', [0, 77, 255])
def test_one_flipped_key_bit_separates_the_paths_within_60_s(patrol_cfg, bit):
    t, a, _ = SecureReference(patrol_cfg, KEY).trajectory(60.0)
    _, b, _ = SecureReference(patrol_cfg, sec.flip_bit(KEY, bit)).trajectory(60.0)
    assert sec.flip_bit(KEY, bit) != KEY
    assert sec.first_separation(t, a, b, 2.5) < 60.0


def test_waypoint_path_stays_in_the_area_at_the_patrol_speed(patrol_cfg):
    t, xy, _ = SecureReference(patrol_cfg, KEY).trajectory(150.0)
    assert np.all(xy >= 0.25 - 1e-9) and np.all(xy <= 9.75 + 1e-9)
    speed = np.hypot(*np.diff(xy, axis=0).T) / np.diff(t)
    assert speed.max() <= patrol_cfg.max_speed_mps + 1e-9
    assert np.median(speed) == pytest.approx(patrol_cfg.max_speed_mps, rel=1e-6)


def test_rekeying_is_bumpless_deterministic_and_changes_the_future(patrol_cfg):
    cfg = sec.secure_patrol_reference(rekey_period_s=20.0,
                                      waypoint={'retarget_on_switch': True})
    plain = sec.secure_patrol_reference(waypoint={'retarget_on_switch': True})
    t, a, _ = SecureReference(cfg, KEY).trajectory(90.0)
    _, a2, _ = SecureReference(cfg, KEY).trajectory(90.0)
    _, p, _ = SecureReference(plain, KEY).trajectory(90.0)
    np.testing.assert_array_equal(a, a2)
    before = t < 20.0
    np.testing.assert_array_equal(a[before], p[before])     # epoch 0 is the plain key
    assert np.max(np.hypot(*(a - p).T)) > 1.0
    step = np.hypot(*np.diff(a, axis=0).T)
    assert step.max() <= cfg.max_speed_mps * cfg.sample_period_s + 1e-9


def test_rekeying_in_track_guidance_keeps_the_speed_cap():
    cfg = sec.secure_patrol_reference(guidance='track', rekey_period_s=20.0,
                                      track={'switching': 'bumpless'}, chaos_step=0.005)
    t, xy, _ = SecureReference(cfg, KEY).trajectory(60.0)
    speed = np.hypot(*np.diff(xy, axis=0).T) / np.diff(t)
    assert speed.max() <= cfg.track.speed_cap_mps + 1e-9


def test_randomized_thresholds_are_used_by_the_switching(patrol_cfg):
    gen = SecureReference(patrol_cfg, KEY)
    assert not np.allclose(gen._thresholds, patrol_cfg.mode_thresholds)
    for s in gen.advance(200.0)[::250]:
        assert s.mode == int(np.searchsorted(gen._thresholds, s.switching_value, 'left'))


# ---------------------------------------------------------------------- secrecy
def test_key_and_derived_values_never_appear_in_repr_errors_or_reports(tmp_path, capsys,
                                                                       patrol_cfg):
    secrets = _secrets(KEY, patrol_cfg)
    gen = SecureReference(patrol_cfg, KEY)
    buf = ReferenceBuffer(gen)
    buf.window(10.0, 1.0, 0.02)
    texts = [repr(gen), str(gen), repr(buf), repr(patrol_cfg)]
    bad = _write(tmp_path / 'open', KEY.hex().encode(), 0o644)
    with pytest.raises(keys.KeyFileError) as err:
        keys.load_key(bad)
    texts.append(str(err.value))
    keyfile = _write(tmp_path / 'key', KEY.hex().encode())
    out = tmp_path / 'report'
    rc = security_cli.main(['--key-file', str(keyfile), '--out', str(out), '--no-plots',
                            '--set', 'n_keys=2', '--set', 'n_model_keys=1',
                            '--set', 'duration_s=200.0', '--set', 'sample_period_s=0.1',
                            '--set', 'observer.horizons_s=[5.0, 20.0]',
                            '--set', 'paths=[chaotic, random_waypoints]'])
    assert rc == 0
    captured = capsys.readouterr()
    report = json.loads((out / 'security.json').read_text())
    assert report['paths']['chaotic']['coverage']['mean'] > 0
    texts += [captured.out, captured.err, (out / 'security.json').read_text(),
              (out / 'security.md').read_text()]
    blob = '\n'.join(texts)
    leaked = [s for s in secrets if s in blob]
    assert not leaked


def test_security_cli_rejects_unknown_keys_and_bad_values_by_name(capsys, tmp_path):
    assert security_cli.main(['--set', 'colour=red', '--out', str(tmp_path)]) == 2
    assert 'colour' in capsys.readouterr().err
    assert security_cli.main(['--set', 'n_keys=0', '--out', str(tmp_path)]) == 2
    assert 'n_keys' in capsys.readouterr().err
    assert security_cli.main(['--set', 'reference.guidance=teleport',
                              '--out', str(tmp_path)]) == 2
    assert 'guidance' in capsys.readouterr().err
    assert security_cli.main(['--set', 'observer.noise_m=-1.0', '--out', str(tmp_path)]) == 2
    assert 'noise_m' in capsys.readouterr().err
