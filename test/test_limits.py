"""limit_command: no command ever exceeds any limit (property-based)."""

import math

import numpy as np
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from chaos_patrol.control.base import Limits, limit_command

ANY = st.floats(allow_nan=True, allow_infinity=True, width=64)
FINITE = st.floats(-50.0, 50.0)
TOL = 1e-12


@st.composite
def limits(draw):
    return Limits(v_max_mps=draw(st.floats(0.0, 5.0)), w_max_rps=draw(st.floats(0.0, 20.0)),
                  a_max_mps2=draw(st.floats(0.01, 20.0)),
                  alpha_max_rps2=draw(st.floats(0.01, 100.0)),
                  wheel_speed_max_mps=draw(st.floats(0.01, 10.0)),
                  half_track_m=draw(st.floats(0.01, 2.0)))


def within_magnitude(c, lim: Limits) -> bool:
    v, w = float(c[0]), float(c[1])
    return (abs(v) <= lim.v_max_mps and abs(w) <= lim.w_max_rps
            and abs(v) + abs(w) * lim.half_track_m <= lim.wheel_speed_max_mps)


@st.composite
def feasible_previous(draw, lim):
    """A previous command inside the magnitude limits (every output of limit_command is)."""
    v = draw(st.floats(-1.0, 1.0)) * lim.v_max_mps
    w = draw(st.floats(-1.0, 1.0)) * lim.w_max_rps
    rim = abs(v) + abs(w) * lim.half_track_m
    if rim > lim.wheel_speed_max_mps:
        v, w = v * lim.wheel_speed_max_mps / rim, w * lim.wheel_speed_max_mps / rim
    assume(within_magnitude((v, w), lim))
    return v, w


@settings(max_examples=600, deadline=None)
@given(data=st.data(), lim=limits(), cmd=st.tuples(ANY, ANY), dt=st.floats(1e-4, 1.0))
@example(data=None, lim=Limits(), cmd=(0.3, -2.0), dt=0.02)
def test_every_limit_holds_at_once(data, lim, cmd, dt):
    prev = (0.25, -1.5) if data is None else data.draw(feasible_previous(lim))
    out = limit_command(cmd, prev, lim, dt)
    assert np.all(np.isfinite(out))
    assert within_magnitude(out, lim), (out, lim)
    assert abs(out[0] - prev[0]) <= lim.a_max_mps2 * dt * (1 + TOL) + TOL
    assert abs(out[1] - prev[1]) <= lim.alpha_max_rps2 * dt * (1 + TOL) + TOL


@settings(max_examples=300, deadline=None)
@given(lim=limits(), cmd=st.tuples(ANY, ANY), prev=st.tuples(ANY, ANY),
       dt=st.one_of(ANY, st.floats(1e-4, 1.0)))
def test_magnitude_limits_hold_from_any_previous_command_and_period(lim, cmd, prev, dt):
    out = limit_command(cmd, prev, lim, dt)
    assert np.all(np.isfinite(out))
    assert within_magnitude(out, lim)


@settings(max_examples=300, deadline=None)
@given(data=st.data(), lim=limits(), dt=st.floats(1e-4, 1.0))
def test_a_command_within_every_limit_passes_unchanged(data, lim, dt):
    prev = data.draw(feasible_previous(lim))
    dv = data.draw(st.floats(-1.0, 1.0)) * lim.a_max_mps2 * dt
    dw = data.draw(st.floats(-1.0, 1.0)) * lim.alpha_max_rps2 * dt
    cmd = (prev[0] + dv, prev[1] + dw)
    assume(within_magnitude(cmd, lim))
    np.testing.assert_array_equal(limit_command(cmd, prev, lim, dt), cmd)


def test_the_rate_limit_cannot_push_a_wheel_over_its_limit():
    # the old limiter scaled (0.3, -2) into the wheel limit, (0.25, -1.67), and then the
    # rate limit around the fast turn moved it to (0.232, -1.92): rim 0.405 > 0.4
    lim = Limits()
    prev = (0.22, -2.0)        # rim 0.40
    out = limit_command((0.3, -2.0), prev, lim, 0.02)
    assert abs(out[0]) + abs(out[1]) * lim.half_track_m <= lim.wheel_speed_max_mps
    assert abs(out[1] - prev[1]) <= lim.alpha_max_rps2 * 0.02 + TOL
    assert out[1] > prev[1] + 0.05      # it still moves towards the command: no lock-up


@settings(max_examples=150, deadline=None)
@given(data=st.data(), lim=limits(), cmd=st.tuples(FINITE, FINITE), dt=st.floats(1e-3, 0.5))
def test_the_result_is_the_nearest_feasible_command(data, lim, cmd, dt):
    # independent answer: a grid over the rate box, in rim-speed units (v, w l)
    prev = data.draw(feasible_previous(lim))
    out = limit_command(cmd, prev, lim, dt)
    l_track = lim.half_track_m
    v, w = float(np.clip(cmd[0], -lim.v_max_mps, lim.v_max_mps)), \
        float(np.clip(cmd[1], -lim.w_max_rps, lim.w_max_rps))
    rim = abs(v) + abs(w) * l_track
    if rim > lim.wheel_speed_max_mps:
        v, w = v * lim.wheel_speed_max_mps / rim, w * lim.wheel_speed_max_mps / rim
    gv = np.linspace(prev[0] - lim.a_max_mps2 * dt, prev[0] + lim.a_max_mps2 * dt, 201)
    gw = np.linspace(prev[1] - lim.alpha_max_rps2 * dt, prev[1] + lim.alpha_max_rps2 * dt, 201)
    V, W = np.meshgrid(gv, gw)
    ok = ((np.abs(V) <= lim.v_max_mps) & (np.abs(W) <= lim.w_max_rps)
          & (np.abs(V) + np.abs(W) * l_track <= lim.wheel_speed_max_mps))
    assume(ok.any())
    d_grid = np.hypot(V[ok] - v, (W[ok] - w) * l_track).min()
    d_out = math.hypot(out[0] - v, (out[1] - w) * l_track)
    # no feasible grid point is nearer (and it is feasible: test_every_limit_holds_at_once)
    assert d_out <= d_grid + 1e-9


def test_non_finite_inputs_hold_or_zero():
    lim = Limits()
    np.testing.assert_array_equal(limit_command((math.nan, math.inf), (0.0, 0.0), lim, 0.02),
                                  [0.0, 0.0])
    np.testing.assert_array_equal(limit_command((0.3, 1.0), (0.1, 0.2), lim, math.nan),
                                  [0.1, 0.2])
