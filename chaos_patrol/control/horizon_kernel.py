"""The hot loops of METHOD.md section 5 as compiled kernels (optional, numba).

:meth:`chaos_patrol.control.horizon.HorizonPredictor.predict` makes about 150 numpy calls
per prediction on arrays of a few hundred elements, and two predictions per control step
spend most of their time in call overhead. :func:`predict_rows` is the same computation as
one ``numba.njit`` function with explicit loops: per channel and row it runs the whole ABM
predictor-corrector over the horizon in scalars, and it uses the block structure of the
level matrices (each level's output depends only on its own two bounds, each channel only
on its own block) instead of the block-diagonal products with their zeros.

It computes what the numpy path computes, in the same order where it matters: the
memberships as ``1 - exp(e log d)`` with the same clipping of d; only the sums are
associated differently (the ABM sums over level outputs after summing the levels), so
the two agree to rounding (``test/test_horizon_kernel.py``). :func:`contract_history` is
the contraction of :meth:`~chaos_patrol.control.horizon.HorizonPredictor.prepare`;
:func:`bbo_candidates`, :func:`bbo_select` and :func:`g_values` are the bookkeeping of a BBO
generation in :func:`~chaos_patrol.control.horizon.tune_population` (its random draws and
the cost stay in Python); :func:`score_rows` adds the BBO cost to the prediction.
:func:`firing_products` is the products of :func:`chaos_patrol.control.fuzzy.rule_firing`
and :func:`delay_costs` the per-candidate least squares of
:class:`chaos_patrol.control.delay.LoopDelayEstimator`: elementwise arithmetic only, so the
same numbers as their numpy code to the bit.

Importing this module imports numba and compiles (or loads from numba's cache) the kernels;
:mod:`chaos_patrol.control.horizon` imports it only when a predictor is built or a
population tuned, and falls back to numpy when numba is not installed. No ROS.
"""

from __future__ import annotations

import math

import numba
import numpy as np

_f8_1 = numba.float64[::1]
_f8_2 = numba.float64[:, ::1]
_f8_3 = numba.float64[:, :, ::1]
_f8_5 = numba.float64[:, :, :, :, ::1]
_SIGNATURE = numba.void(_f8_2, _f8_2, _f8_1, _f8_2, _f8_1, numba.float64, numba.float64,
                        numba.boolean, numba.int64[::1], numba.int64, _f8_5, _f8_5,
                        _f8_1, _f8_1, _f8_2, _f8_3, numba.int64[::1])


@numba.njit(_SIGNATURE, cache=True, error_model='numpy', nogil=True)
def predict_rows(pred, corr, gain, offset, exponents, tiny, d_max, clip, n_vary, delay,
                 num, den, y0, f0, nu, out, used):  # pragma: no cover - compiled
    """ABM prediction of ``D^q y = f[X_f] + nu`` over the horizon for every channel and row.

    Parameters
    ----------
    pred, corr : ndarray, shape (n + 1, n + 1)
        Predictor and corrector tables times h^q; ``corr[x, x]`` weighs F^p_x.
    gain : ndarray, shape (2,)
        Distance of a value y to the N and P centres: ``d_j = gain[j] y + offset[c, j]``.
    offset : ndarray, shape (C, 2)
    exponents : ndarray, shape (K,)
        Membership ``1 - d ** exponents[k]`` of bound k (K = 2 L, L distinct levels).
    tiny, d_max : float
        Clipping of d (when ``clip``) to [tiny, d_max].
    clip : bool
    n_vary : ndarray of int, shape (n,)
        Varying inputs of X_f at step x (``n_vary[x - 1]``).
    delay : int
        tau [samples]: varying input k at step x is the corrected value of step x - k tau.
    num, den : ndarray, shape (n + 1, C, L, 16, 2)
        Per step x, channel, level, combination a of the varying inputs' MFs (input 0 the
        most significant bit) and bound b: the weight of the product of the varying
        memberships in the level's numerator and denominator (history inputs contracted,
        level weights folded into num); only the first ``2 ** n_vary`` combinations are
        used.
    y0, f0 : ndarray, shape (C,)
    nu : ndarray, shape (C, M)
    out : ndarray, shape (n + 1, C, M)
        Receives the predicted values; row 0 = y0.
    used : ndarray of int, shape (C,)
        Only the first ``used[c]`` rows of channel c are predicted; the others hold y0 (a
        BBO batch pads a channel with rows whose scores are not read).
    """
    n = pred.shape[0] - 1
    C, M = nu.shape
    K = exponents.shape[0]
    L = K // 2
    F = np.empty(n + 1)                    # F_i + nu of the ABM sums
    memb = np.empty((n + 1, 2, K))         # memberships of the corrected values
    mem = np.empty((2, K))                 # ... of the value being evaluated
    prod = np.empty((16, K))               # products of the varying inputs' memberships
    for c in range(C):
        g0, g1 = gain[0], gain[1]
        o0, o1 = offset[c, 0], offset[c, 1]
        for r in range(used[c], M):
            for x in range(n + 1):
                out[x, c, r] = y0[c]
        for r in range(min(used[c], M)):
            nu_r = nu[c, r]
            y_start = y0[c]
            out[0, c, r] = y_start
            F[0] = f0[c] + nu_r
            for x in range(1, n + 1):
                v = n_vary[x - 1]
                for corrected in range(2):
                    if corrected == 0:
                        s = 0.0
                        for i in range(x):
                            s += pred[x, i] * F[i]
                        y = y_start + s
                    else:
                        s = corr[x, x] * F[x]
                        for i in range(x):
                            s += corr[x, i] * F[i]
                        y = y_start + s
                        out[x, c, r] = y
                        if x == n:           # F at the last corrected value is unused
                            break
                    # memberships 1 - d^e of y in both MFs
                    d0 = g0 * y + o0
                    d1 = g1 * y + o1
                    if clip:                 # (comparisons keep a NaN, as numpy's)
                        d0 = tiny if d0 < tiny else (d_max if d0 > d_max else d0)
                        d1 = tiny if d1 < tiny else (d_max if d1 > d_max else d1)
                    l0 = math.log(d0)
                    l1 = math.log(d1)
                    for k in range(K):
                        mem[0, k] = 1.0 - math.exp(l0 * exponents[k])
                        mem[1, k] = 1.0 - math.exp(l1 * exponents[k])
                    if corrected == 1:
                        for j in range(2):
                            for k in range(K):
                                memb[x, j, k] = mem[j, k]
                    # times the memberships of the other varying inputs (values x - k tau)
                    for j in range(2):
                        for k in range(K):
                            prod[j, k] = mem[j, k]
                    width = 2
                    for inp in range(1, v):
                        past = x - inp * delay
                        for a in range(width - 1, -1, -1):
                            for b in range(1, -1, -1):
                                for k in range(K):
                                    prod[2 * a + b, k] = prod[a, k] * memb[past, b, k]
                        width *= 2
                    # level outputs: numerator / denominator, each level on its own bounds
                    f = 0.0
                    for lev in range(L):
                        sn = 0.0
                        sd = 0.0
                        for a in range(width):
                            for b in range(2):
                                w = prod[a, 2 * lev + b]
                                sn += num[x, c, lev, a, b] * w
                                sd += den[x, c, lev, a, b] * w
                        f += sn / sd
                    F[x] = f + nu_r


_SCORE_SIGNATURE = numba.void(_f8_2, _f8_2, _f8_1, _f8_2, _f8_1, numba.float64, numba.float64,
                              numba.boolean, numba.int64[::1], numba.int64, _f8_5, _f8_5,
                              _f8_1, _f8_1, _f8_2, numba.int64[::1], numba.float64,
                              numba.float64, _f8_1, _f8_1, _f8_2, _f8_2, numba.float64, _f8_2)


@numba.njit(_SCORE_SIGNATURE, cache=True, error_model='numpy', nogil=True)
def score_rows(pred, corr, gain, offset, exponents, tiny, d_max, wide, n_vary, delay, num,
               den, y0, f0, nu, used, f_bound, reach, y_low, y_high, target, demand, tie,
               cost):  # pragma: no cover - compiled
    """The tracking cost of every row: :func:`predict_rows`, then ``sum_x (y(x) -
    target[x - 1])^2 + tie (demand - nu)^2``, in the order of the numpy expression of
    :meth:`chaos_patrol.control.horizon.HorizonPredictor.tracking_cost` (the squared errors
    summed from x = 1 on, then the tie term added), so the costs are the same to the bit.

    The inputs are clipped unless ``wide`` (MFs at least a partition wide) and no
    predicted value can leave them: ``y0 -+ (f_bound + max |nu|) reach`` inside (y_low,
    y_high) in every channel (the test of
    :meth:`~chaos_patrol.control.horizon.HorizonPredictor.predict`; a NaN clips).

    Parameters
    ----------
    pred ... used
        As :func:`predict_rows` (its ``out`` is allocated here), ``wide`` in place of clip.
    f_bound, reach : float
        A bound of |f| and the largest move of the ABM sums per unit of f + nu.
    y_low, y_high : ndarray, shape (C,)
        The input range of each channel.
    target : ndarray, shape (n, C)
    demand : ndarray, shape (C, M)
        The control each row asks for before its saturation to ``nu``.
    cost : ndarray, shape (C, M)
        Receives the costs; 0 in the rows that ``used`` leaves out.
    """
    n = pred.shape[0] - 1
    C, M = nu.shape
    largest = 0.0
    for c in range(C):
        for r in range(M):
            a = abs(nu[c, r])
            if a > largest or a != a:        # (a NaN stays: numpy's max propagates it)
                largest = a
    span = (f_bound + largest) * reach
    inside = wide
    for c in range(C):
        if not (y_low[c] < y0[c] - span and y0[c] + span < y_high[c]):
            inside = False
    out = np.empty((n + 1, C, M))
    predict_rows(pred, corr, gain, offset, exponents, tiny, d_max, not inside, n_vary,
                 delay, num, den, y0, f0, nu, out, used)
    for c in range(C):
        for r in range(M):
            if r >= used[c]:
                cost[c, r] = 0.0
                continue
            e = out[1, c, r] - target[0, c]
            s = e * e
            for x in range(2, n + 1):
                e = out[x, c, r] - target[x - 1, c]
                s += e * e
            b = demand[c, r] - nu[c, r]
            b *= b
            b *= tie
            cost[c, r] = s + b


_PREPARE_SIGNATURE = numba.void(_f8_3, numba.float64[:, :, :, ::1], numba.int64[::1],
                                numba.int64[::1], numba.int64, _f8_5, _f8_5)


@numba.njit(_PREPARE_SIGNATURE, cache=True, error_model='numpy', nogil=True)
def contract_history(merged, memb, bounds, n_vary, delay, num,
                     den):  # pragma: no cover - compiled
    """The level weights ``num``, ``den`` of :func:`predict_rows` from the history inputs.

    At step x the inputs k >= v = ``n_vary[x - 1]`` of X_f are the history values
    xi_hat(t - (k tau - x)); their memberships are multiplied into the rules' firing
    (input v the most significant of the fixed inputs) and contracted with the consequents.

    Parameters
    ----------
    merged : ndarray, shape (C, 16, K)
        Consequents with the level weights folded in (equal levels merged), rule index
        ``a 2^(4-v) + f`` for varying combination a and fixed combination f.
    memb : ndarray, shape (C, 3 tau + 1, 2, K_all)
        Memberships of xi_hat(t - j) at every level and bound.
    bounds : ndarray of int, shape (K,)
        The column of ``memb`` of each bound k of the distinct levels.
    num, den : ndarray, shape (n + 1, C, L, 16, 2)
        Written for x = 1..n and the first ``2 ** n_vary[x - 1]`` combinations.
    """
    C, _, K = merged.shape
    n = n_vary.shape[0]
    w = np.empty(16)
    for x in range(1, n + 1):
        v = n_vary[x - 1]
        n_fixed = 1 << (4 - v)
        for c in range(C):
            for k in range(K):
                lev, b = k // 2, k % 2
                # w[f]: products of the fixed inputs' memberships, ((m_v m_v+1) m_v+2)
                w[0] = 1.0
                width = 1
                for inp in range(v, 4):
                    j = inp * delay - x
                    for f in range(width - 1, -1, -1):     # (1 m is m exactly)
                        w[2 * f + 1] = w[f] * memb[c, j, 1, bounds[k]]
                        w[2 * f] = w[f] * memb[c, j, 0, bounds[k]]
                    width *= 2
                total = 0.0
                for f in range(n_fixed):
                    total += w[f]
                for a in range(1 << v):
                    s = 0.0
                    for f in range(n_fixed):
                        s += merged[c, a * n_fixed + f, k] * w[f]
                    num[x, c, lev, a, b] = s
                    den[x, c, lev, a, b] = total


_CANDIDATES_SIGNATURE = numba.int64(_f8_3, _f8_2, _f8_2, _f8_2, _f8_2, _f8_2, _f8_1, _f8_2,
                                    numba.float64, numba.float64, _f8_1, numba.float64,
                                    numba.float64, _f8_2, numba.int64, _f8_3,
                                    numba.boolean[:, ::1], numba.int64[:, ::1], _f8_2,
                                    numba.int64[::1])


@numba.njit(_CANDIDATES_SIGNATURE, cache=True, error_model='numpy', nogil=True)
def bbo_candidates(pop, u_migrate, u_partner, u_mutate, noise, extra, immigration, cdf, eta,
                   mutation_rate, sigma, low, high, xi, quantum, cand, changed, rows,
                   values, counts):  # pragma: no cover - compiled
    """One BBO generation's candidates and the rows to score (:func:`horizon.tune_population`).

    The arithmetic of :meth:`chaos_patrol.control.bbo.BBO.candidates` row by row: a row
    migrates if ``u_migrate < immigration`` towards the partner its CDF row picks
    (``P_j + eta (P_j' - P_j)``), and is mutated if ``u_mutate < mutation_rate`` by the next
    noise row (C order), clipped to [low, high].

    Parameters
    ----------
    pop : ndarray, shape (C, N, D)
        Sorted best first.
    u_migrate, u_partner, u_mutate : ndarray, shape (C, N)
    noise, extra : ndarray, shapes (n_mutated, P), (n_mutated, D - P)
        The mutation noise of each mutated row: variables below P from ``noise``, the
        others from ``extra`` (:meth:`chaos_patrol.control.bbo.BBO.draws_split`).
    immigration : ndarray, shape (N,)
    cdf : ndarray, shape (N, N)
    sigma : ndarray, shape (D,)
    xi : ndarray, shape (C, D)
        Regressor of g: a candidate's value is ``cand @ xi``.
    quantum : int
        The count k of rows to score is the largest per-channel count of changed
        candidates rounded up to a multiple of quantum (at most N).
    cand : ndarray, shape (C, N, D)
        Receives the candidates.
    changed : ndarray of bool, shape (C, N)
    rows, values : ndarray, shape (C, N)
        Receive, in the first k columns, each channel's changed rows first (then unchanged
        ones as padding), in order, and their g values.

    Returns
    -------
    k
    """
    C, N, D = pop.shape
    P = noise.shape[1]
    n_mut = 0
    most = 0
    for c in range(C):
        count = 0
        for j in range(N):
            migrate = u_migrate[c, j] < immigration[j]
            partner = j
            if migrate:
                partner = 0
                for i in range(N):
                    if cdf[j, i] < u_partner[c, j]:
                        partner += 1
                partner = min(partner, N - 1)
            for d in range(D):
                p = pop[c, j, d]
                cand[c, j, d] = (pop[c, partner, d] - p) * eta + p
            mutate = u_mutate[c, j] < mutation_rate
            if mutate:
                for d in range(D):
                    z = noise[n_mut, d] if d < P else extra[n_mut, d - P]
                    moved = sigma[d] * z + cand[c, j, d]
                    moved = low if moved < low else moved
                    cand[c, j, d] = high if moved > high else moved
                n_mut += 1
            changed[c, j] = migrate or mutate
            count += changed[c, j]
        counts[c] = count
        most = max(most, count)
    k = min(N, -(-most // quantum) * quantum)
    for c in range(C):
        i = 0
        for first in (True, False):
            for j in range(N):
                if i < k and changed[c, j] == first:
                    rows[c, i] = j
                    s = 0.0
                    for d in range(D):
                        s += cand[c, j, d] * xi[c, d]
                    values[c, i] = s
                    i += 1
    return k


_SELECT_SIGNATURE = numba.void(_f8_3, _f8_2, _f8_3, numba.boolean[:, ::1], numba.int64[:, ::1],
                               _f8_2, _f8_3, _f8_2)


@numba.njit(_SELECT_SIGNATURE, cache=True, error_model='numpy', nogil=True)
def bbo_select(pop, cost, cand, changed, rows, scored, pop_out, cost_out
               ):  # pragma: no cover - compiled
    """Keep each changed candidate only if strictly better, then sort best first (stable).

    Parameters
    ----------
    pop, cand : ndarray, shape (C, N, D)
    cost : ndarray, shape (C, N)
    changed : ndarray of bool, shape (C, N)
    rows, scored : ndarray, shape (C, k)
        The scored rows of :func:`bbo_candidates` and their (finite or +inf) costs.
    pop_out, cost_out : ndarray, shapes (C, N, D), (C, N)
        Receive the new population and its costs.
    """
    C, N, D = pop.shape
    k = rows.shape[1]
    new_cost = np.empty(N)
    take = np.empty(N, dtype=np.bool_)
    for c in range(C):
        for j in range(N):
            new_cost[j] = cost[c, j]
            take[j] = False
        for i in range(k):
            j = rows[c, i]
            if changed[c, j] and scored[c, i] < cost[c, j]:
                new_cost[j] = scored[c, i]
                take[j] = True
        order = np.argsort(new_cost, kind='mergesort')
        for i in range(N):
            j = order[i]
            cost_out[c, i] = new_cost[j]
            source = cand if take[j] else pop
            for d in range(D):
                pop_out[c, i, d] = source[c, j, d]


@numba.njit(numba.void(_f8_3, _f8_2, _f8_2), cache=True, nogil=True)
def g_values(pop, xi, out):  # pragma: no cover - compiled
    """``out[c, j] = pop[c, j] @ xi[c]``, summed as :func:`bbo_candidates` sums (so that a
    candidate equal to its row has its row's value to the bit, and ties stay ties)."""
    C, N, D = pop.shape
    for c in range(C):
        for j in range(N):
            s = 0.0
            for d in range(D):
                s += pop[c, j, d] * xi[c, d]
            out[c, j] = s


_DELAY_SIGNATURE = numba.void(_f8_2, numba.int64, numba.int64, numba.float64, numba.float64,
                              _f8_2, _f8_2, numba.float64, _f8_1)


@numba.njit(_DELAY_SIGNATURE, cache=True, error_model='numpy', nogil=True)
def delay_costs(sums, newest, window, measured, lam, sxx, sxy, syy, cost
                ):  # pragma: no cover - compiled
    """One period of :meth:`chaos_patrol.control.delay.LoopDelayEstimator._update`: the
    forgotten sums and the least-squares residual of every candidate delay d.

    Parameters
    ----------
    sums : ndarray, shape (2, S)
        Cumulative turn (row 0) and distance (row 1) of the commands, the newest in column
        ``newest`` (:class:`~chaos_patrol.control.delay.MotionHistory`).
    window : int
        Periods per increment; candidate d reads the increment ending d periods before the
        newest.
    measured, lam, syy : float
        The measured heading change, the forgetting factor, the (updated) sum of squares of
        the measurements.
    sxx, sxy : ndarray, shapes (3, D), (2, D)
        Updated in place (as the numpy path: ``s * lam + x * y``).
    cost : ndarray, shape (D,)
        Receives the residuals.
    """
    for d in range(cost.shape[0]):
        end = newest - d
        turn = sums[0, end] - sums[0, end - window]
        dist = sums[1, end] - sums[1, end - window]
        sxx[0, d] = sxx[0, d] * lam + turn * turn
        sxx[1, d] = sxx[1, d] * lam + turn * dist
        sxx[2, d] = sxx[2, d] * lam + dist * dist
        sxy[0, d] = sxy[0, d] * lam + turn * measured
        sxy[1, d] = sxy[1, d] * lam + dist * measured
        reg = 1e-9 + 1e-6 * (sxx[0, d] + sxx[2, d])
        a00 = sxx[0, d] + reg
        a01 = sxx[1, d]
        a11 = sxx[2, d] + reg
        det = a00 * a11 - a01 * a01
        beta0 = (a11 * sxy[0, d] - a01 * sxy[1, d]) / det
        beta1 = (a00 * sxy[1, d] - a01 * sxy[0, d]) / det
        cost[d] = syy - (beta0 * sxy[0, d] + beta1 * sxy[1, d])


@numba.njit(numba.void(numba.float64[:, :, :, ::1], _f8_3), cache=True, nogil=True)
def firing_products(memb, fire):  # pragma: no cover - compiled
    """The rules' firing ``((m_1 m_2) m_3) m_4`` of :func:`chaos_patrol.control.fuzzy.
    rule_firing`: memb (B, 4, 2, K) -> fire (B, 16, K), rule 8 a_1 + 4 a_2 + 2 a_3 + a_4."""
    B, _, _, K = memb.shape
    for b in range(B):
        for a1 in range(2):
            for a2 in range(2):
                for a3 in range(2):
                    for a4 in range(2):
                        r = 8 * a1 + 4 * a2 + 2 * a3 + a4
                        for k in range(K):
                            fire[b, r, k] = (memb[b, 0, a1, k] * memb[b, 1, a2, k]
                                             * memb[b, 2, a3, k]) * memb[b, 3, a4, k]
