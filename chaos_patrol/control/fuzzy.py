"""Interval type-3 and type-2 fuzzy logic systems in regressor form (METHOD.md section 3).

Both systems have four inputs with two membership functions each (``N`` centred at -1 and
``P`` centred at +1 of the normalised input), hence 2**4 = 16 rules, and both are evaluated
on a list of *levels* alpha_m with weights w_m:

* the interval type-3 system (:class:`IntervalType3FLS`) has ``n_alpha`` horizontal slices
  with levels (alpha_lo_k, alpha_hi_k); its levels are all those numbers and its weights are
  alpha / sum(alpha), which is the output formula of METHOD.md section 3,
  ``f = sum_k(alpha_lo_k l_lo_k + alpha_hi_k l_hi_k) / sum_k(alpha_lo_k + alpha_hi_k)``;
* the interval type-2 counterpart (:class:`IntervalType2FLS`) has one level with weight 1.

Membership at level alpha (0 < alpha <= 1) for a normalised distance d in [0, 1] from the
centre: ``1 - d**alpha`` and ``1 - d**(1/alpha)``. Because d**alpha >= d**(1/alpha) on
[0, 1] for alpha <= 1, ``1 - d**alpha`` is always the *lower* and ``1 - d**(1/alpha)`` the
*upper* membership (the check METHOD.md asks for; :meth:`LevelFLS.memberships` relies on
it and the tests verify it).

For level m the output is ``l_m = sum_l(mu_up_l th_up_lm + mu_lo_l th_lo_lm) /
sum_l(mu_up_l + mu_lo_l)`` and ``f = sum_m w_m l_m = theta @ xi(x)``: linear in the
consequents theta, with a regressor xi >= 0 that sums to 1, so ``|f| <= max|theta|``.

Consequent layout: ``theta.reshape(16, n_levels, 2)``, axis 0 the rule (input 1 the most
significant binary digit, 0 = N, 1 = P), axis 1 the level, axis 2 the bound (0 = upper
membership, 1 = lower membership). Type-3 with n_alpha slices: 16 * 2 n_alpha * 2 = 64
n_alpha consequents (4 numbers per rule per slice); type-2: 32.

Inputs are expected normalised (the caller scales them); they are clipped to [-1, 1].
Numpy; :func:`rule_firing` runs its products as a compiled kernel where numba is installed.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

N_INPUTS = 4
N_MFS = 2
N_RULES = N_MFS ** N_INPUTS
# Smallest distance used inside log(); tiny**alpha is far below float resolution of 1.
_TINY = 1e-300


class LevelFLS:
    """Interval fuzzy system evaluated on a list of alpha levels (common engine).

    Parameters
    ----------
    levels : sequence of float, shape (n_levels,)
        Alpha levels, each in (0, 1].
    weights : sequence of float, shape (n_levels,)
        Non-negative weights of the level outputs; normalised to sum to 1.
    mf_half_width : float
        Half-width of both membership functions in normalised input units (> 1, so that
        every input value has a positive membership somewhere; 2 gives a partition).
    """

    def __init__(self, levels: Sequence[float], weights: Sequence[float],
                 mf_half_width: float = 2.0):
        levels = np.asarray(levels, dtype=float).ravel()
        weights = np.asarray(weights, dtype=float).ravel()
        if levels.size == 0 or levels.shape != weights.shape:
            raise ValueError('levels and weights must be non-empty and of equal length')
        if not np.all((levels > 0.0) & (levels <= 1.0)):
            raise ValueError(f'alpha levels must lie in (0, 1], got {levels.tolist()}')
        if not (np.all(weights >= 0.0) and weights.sum() > 0.0):
            raise ValueError(f'level weights must be >= 0 with a positive sum, got '
                             f'{weights.tolist()}')
        if not (math.isfinite(mf_half_width) and mf_half_width > 1.0):
            raise ValueError(f'mf_half_width must be > 1, got {mf_half_width!r}')
        self.levels = levels
        self.weights = weights / weights.sum()
        self.mf_half_width = float(mf_half_width)
        self.n_levels = levels.size
        self.n_params = N_RULES * self.n_levels * 2
        # exponents[m, 0] -> upper membership 1 - d**(1/alpha); [m, 1] -> lower 1 - d**alpha
        self.exponents = np.stack([1.0 / levels, levels], axis=1)
        self._d_max = min(1.0, 2.0 / self.mf_half_width)
        # distance of input z from the centres: d_N = (z + 1)/w, d_P = (1 - z)/w
        self._d_gain = np.array([1.0, -1.0]) / self.mf_half_width
        self._d_offset = np.array([1.0, 1.0]) / self.mf_half_width

    def distances(self, x) -> np.ndarray:
        """Normalised distances to the two MF centres, shape (..., 4, 2), in [0, 1]."""
        d = np.asarray(x, dtype=float)[..., None] * self._d_gain
        d += self._d_offset
        # clipping d_N = (z+1)/w and d_P = (1-z)/w to [0, min(1, 2/w)] is clipping z to
        # [-1, 1] (and, for w < 2, ending the far MF's support at d = 1)
        return np.clip(d, 0.0, self._d_max, out=d)

    def memberships(self, x) -> np.ndarray:
        """Upper and lower memberships of every input in every MF at every level.

        Parameters
        ----------
        x : array_like, shape (..., 4)
            Normalised inputs.

        Returns
        -------
        ndarray, shape (..., 4, 2, n_levels, 2)
            Axis -3 the MF (N, P), -2 the level, -1 the bound (0 upper, 1 lower).
        """
        d = np.asarray(x, dtype=float)[..., None] * self._d_gain
        d += self._d_offset
        # the distances of :meth:`distances`, kept >= _TINY for the log (one ufunc each)
        np.maximum(d, _TINY, out=d)
        np.minimum(d, self._d_max, out=d)
        np.log(d, out=d)
        out = d[..., None, None] * self.exponents
        np.exp(out, out=out)
        return np.subtract(1.0, out, out=out)

    def regressor(self, x) -> np.ndarray:
        """Regressor xi(x) with f = theta @ xi; non-negative, sums to 1.

        Parameters
        ----------
        x : array_like, shape (..., 4)

        Returns
        -------
        ndarray, shape (..., n_params)
        """
        return self.regressor_from_firing(self.firing(x))

    def firing(self, x) -> np.ndarray:
        """Rule firing strengths at every level and bound, shape (..., 16, n_levels, 2)."""
        m = self.memberships(x)
        lead = m.shape[:-4]
        fire = rule_firing(m.reshape(lead + (N_INPUTS, N_MFS, -1)))
        return fire.reshape(lead + (N_RULES, self.n_levels, 2))

    def regressor_from_firing(self, fire: np.ndarray) -> np.ndarray:
        """Regressor from the firing strengths (..., 16, n_levels, 2) of :meth:`firing`."""
        total = fire.sum(axis=(-3, -1))               # (..., n_levels)
        scale = self.weights / total
        return (fire * scale[..., None, :, None]).reshape(fire.shape[:-3] + (self.n_params,))

    def evaluate(self, theta, x) -> np.ndarray:
        """Output f(x | theta).

        Parameters
        ----------
        theta : array_like, shape (..., n_params)
            Consequents (broadcast against the leading axes of ``x``).
        x : array_like, shape (..., 4)
        """
        return np.sum(np.asarray(theta) * self.regressor(x), axis=-1)

    def evaluate_population(self, population, x) -> np.ndarray:
        """Outputs of a whole population of consequent vectors at one input, in one product.

        Parameters
        ----------
        population : ndarray, shape (N, n_params)
        x : array_like, shape (4,)

        Returns
        -------
        ndarray, shape (N,)
        """
        return np.asarray(population) @ self.regressor(x)


def rule_firing(memb: np.ndarray) -> np.ndarray:
    """Firing strengths of the 16 rules: the products of the four inputs' memberships.

    Parameters
    ----------
    memb : ndarray, shape (..., 4, 2, K)
        Memberships of every input in both MFs (K values each, e.g. levels x bounds).

    Returns
    -------
    ndarray, shape (..., 16, K)
        Rule r = 8 a_1 + 4 a_2 + 2 a_3 + a_4 (a_k the MF of input k, 0 = N) fires with
        ``((m_1 m_2) m_3) m_4``; the products run on 3-D arrays over the flattened leading
        axes (cheaper than broadcasting the 7-D product).
    """
    lead, K = memb.shape[:-3], memb.shape[-1]
    m = memb.reshape(-1, N_INPUTS, N_MFS, K)
    kernel = _kernels()
    if kernel is not None:        # the same products, compiled (one call instead of eight)
        fire = np.empty((m.shape[0], N_RULES, K))
        kernel.firing_products(np.ascontiguousarray(m, dtype=float), fire)
        return fire.reshape(lead + (N_RULES, K))
    fire = m[:, 0, :, None, :] * m[:, 1, None, :, :]                   # (B, 2, 2, K)
    for k in range(2, N_INPUTS):
        fire = fire.reshape(m.shape[0], -1, 1, K) * m[:, k, None, :, :]
    return fire.reshape(lead + (N_RULES, K))


def _kernels():
    """The compiled kernels' module (:func:`chaos_patrol.control.horizon.load_kernels`,
    asked each time, so a numpy-only run stays one) or None."""
    if not _HORIZON:          # (horizon imports this module: look it up when first needed)
        from chaos_patrol.control import horizon
        _HORIZON.append(horizon)
    return _HORIZON[0].load_kernels()[0]


_HORIZON: list = []


class IntervalType3FLS(LevelFLS):
    """Interval type-3 FLS with ``n_alpha`` slices (METHOD.md section 3).

    Parameters
    ----------
    alpha_slices : sequence of (alpha_lo, alpha_hi) pairs
        Levels of each slice, 0 < alpha_lo <= alpha_hi <= 1 (equal values collapse the
        slice; collapsing every slice onto one level gives the type-2 system).
    mf_half_width : float
        See :class:`LevelFLS`.
    """

    def __init__(self, alpha_slices: Sequence[Sequence[float]] = ((0.2, 0.5), (0.5, 0.9)),
                 mf_half_width: float = 2.0):
        slices = np.asarray(alpha_slices, dtype=float)
        if slices.ndim != 2 or slices.shape[1] != 2 or slices.shape[0] < 1:
            raise ValueError(f'alpha_slices must be (lo, hi) pairs, got {alpha_slices!r}')
        if np.any(slices[:, 0] > slices[:, 1]):
            raise ValueError(f'each slice needs alpha_lo <= alpha_hi, got {slices.tolist()}')
        levels = slices.ravel()
        super().__init__(levels, levels, mf_half_width)
        self.alpha_slices = slices
        self.n_alpha = slices.shape[0]
        self.kind = 't3'


class IntervalType2FLS(LevelFLS):
    """Interval type-2 counterpart: one footprint of uncertainty at level ``alpha``.

    Its output is ``sum_l(mu_up th_up + mu_lo th_lo) / sum_l(mu_up + mu_lo)``, the type-3
    slice formula with a single level.
    """

    def __init__(self, alpha: float = 0.5, mf_half_width: float = 2.0):
        super().__init__([alpha], [1.0], mf_half_width)
        self.alpha = float(alpha)
        self.kind = 't2'


def make_fls(fuzzy_type: str, alpha_slices: Sequence[Sequence[float]], t2_alpha: float,
             mf_half_width: float) -> LevelFLS:
    """Build the type-3 (``'t3'``) or type-2 (``'t2'``) system."""
    if fuzzy_type == 't3':
        return IntervalType3FLS(alpha_slices, mf_half_width)
    if fuzzy_type == 't2':
        return IntervalType2FLS(t2_alpha, mf_half_width)
    raise ValueError(f"fuzzy_type must be 't3' or 't2', got {fuzzy_type!r}")
