"""Fractional operators: Grünwald–Letnikov over a short memory, and the fractional ABM method.

* :func:`gl_weights` -- the Grünwald–Letnikov weights c_0 = 1, c_j = c_{j-1}(1 - (1+gamma)/j)
  (METHOD.md section 4).
* :class:`GLOperator` -- a stepper for D^gamma over a fixed window of ``window`` past
  samples: gamma > 0 a Caputo-type derivative, gamma < 0 a (leaky) fractional integral. It
  can also solve ``D^gamma y = rhs`` one step at a time. Memory and cost per step are fixed.
* :class:`FractionalABM` -- the Adams–Bashforth–Moulton predictor–corrector of METHOD.md
  section 5 restarted at t with step h, vectorised over any population of initial values;
  its coefficient tables are computed once.

Pure numpy.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np


def gl_weights(order: float, n: int) -> np.ndarray:
    """Grünwald–Letnikov weights c_0..c_n of D^order by the recursion of METHOD.md section 4.

    ``c_j = (-1)^j binom(order, j)``; ``order < 0`` gives the fractional integral.

    Returns
    -------
    ndarray, shape (n + 1,)
    """
    if n < 0:
        raise ValueError(f'n must be >= 0, got {n}')
    c = np.empty(n + 1)
    c[0] = 1.0
    for j in range(1, n + 1):
        c[j] = c[j - 1] * (1.0 - (1.0 + order) / j)
    return c


class GLOperator:
    """Grünwald–Letnikov D^order over a fixed short-memory window (a stepper owning its state).

    With samples x_n spaced h apart and L = ``window``:

    * order > 0 (derivative, Caputo form on the window):
      ``D x_n = h^-order sum_{j=0}^{L} c_j (x_{n-j} - x_{n-L})``; the history before the
      first sample is that sample (a constant past has zero derivative);
    * order < 0 (integral): ``D x_n = h^-order sum_{j=0}^{L} c_j x_{n-j}``; the history
      before the first sample is zero (the integral starts there and forgets after L).

    While fewer than L samples have been seen the formulas are exact GL sums over the whole
    history. A ring buffer of L + 1 samples and precomputed rotated weight rows make every
    step one (L+1)-vector product: the cost never grows with run time.

    Parameters
    ----------
    order : float
        gamma, non-zero, |gamma| <= 2.
    window : int
        L >= 1, number of past samples remembered.
    shape : tuple
        Shape of one sample (scalars: ``()``).
    """

    def __init__(self, order: float, window: int, shape: tuple = ()):
        if not (math.isfinite(order) and order != 0.0 and abs(order) <= 2.0):
            raise ValueError(f'order must be non-zero with |order| <= 2, got {order!r}')
        if int(window) != window or window < 1:
            raise ValueError(f'window must be an integer >= 1, got {window!r}')
        self.order = float(order)
        self.window = int(window)
        self.shape = tuple(shape)
        n = self.window + 1
        c = gl_weights(self.order, self.window)
        self.weights = c
        # rows[p] @ buffer == sum_j c_j x_{n-j} when the newest sample sits in slot p
        idx = (np.arange(n)[:, None] - np.arange(n)[None, :]) % n   # [p, slot] -> j
        rows = c[idx]
        if self.order > 0.0:
            oldest = (np.arange(n) + 1) % n
            rows[np.arange(n), oldest] -= c.sum()
        self._rows = rows
        self._size = int(np.prod(self.shape, dtype=int))
        self._buf = np.zeros((n, self._size))
        self._pos = 0
        self._started = False

    def reset(self) -> None:
        """Forget the history."""
        self._buf[:] = 0.0
        self._pos = 0
        self._started = False

    def _push_slot(self, first: np.ndarray) -> int:
        if not self._started:
            if self.order > 0.0:
                self._buf[:] = first
            self._started = True
        self._pos = (self._pos + 1) % (self.window + 1)
        return self._pos

    def step(self, x, h: float) -> np.ndarray:
        """Push sample ``x`` (shape ``shape``) and return D^order at it.

        Parameters
        ----------
        x : array_like
            The newest sample.
        h : float
            Sample spacing [s], > 0.
        """
        flat = np.asarray(x, dtype=float).reshape(self._size)
        p = self._push_slot(flat)
        self._buf[p] = flat
        out = self._rows[p] @ self._buf
        out *= h ** (-self.order)
        return out.reshape(self.shape)

    def solve(self, rhs, h: float, y0=None) -> np.ndarray:
        """Advance ``D^order y = rhs`` by one step and return the new y (order > 0 only).

        The new sample solves ``h^-order sum_j c_j (y_{n-j} - y_{n-L}) = rhs`` (an explicit
        scheme when ``rhs`` was evaluated at the previous sample). ``y0`` starts the
        history if no sample was pushed yet.
        """
        if self.order <= 0.0:
            raise ValueError('solve() needs a derivative (order > 0)')
        if not self._started:
            if y0 is None:
                raise ValueError('solve() needs y0 before the first sample')
            self.push(y0)
        n = self.window + 1
        p = (self._pos + 1) % n
        self._buf[p] = 0.0
        partial = self._rows[p] @ self._buf   # new slot has weight c_0 = 1
        y = np.asarray(rhs, dtype=float).reshape(self._size) * h ** self.order - partial
        self._pos = p
        self._buf[p] = y
        return y.reshape(self.shape)

    def push(self, x) -> None:
        """Append a sample without computing the operator (e.g. to start a history)."""
        flat = np.asarray(x, dtype=float).reshape(self._size)
        p = self._push_slot(flat)
        self._buf[p] = flat

    @property
    def last(self) -> np.ndarray:
        """The newest sample."""
        return self._buf[self._pos].reshape(self.shape).copy()

    def set_last(self, x) -> None:
        """Overwrite the newest sample (e.g. after projecting it onto a box)."""
        self._buf[self._pos] = np.asarray(x, dtype=float).reshape(self._size)


def abm_tables(order: float, n_steps: int) -> tuple[np.ndarray, np.ndarray, float]:
    """Coefficient tables of the fractional ABM method for ``n_steps`` steps (h = 1).

    Returns
    -------
    predictor : ndarray, shape (n_steps + 1, n_steps + 1)
        ``predictor[x, i] = b(x, i) / Gamma(q+1)`` for i < x, else 0.
    corrector : ndarray, shape (n_steps + 1, n_steps + 1)
        ``corrector[x, i] = a(x, i) / Gamma(q+2)`` for i < x, else 0.
    corrector_new : float
        ``1 / Gamma(q+2)``, the weight of F^p_x.
    Multiply all by h**q.
    """
    q = float(order)
    n = int(n_steps)
    pred = np.zeros((n + 1, n + 1))
    corr = np.zeros((n + 1, n + 1))
    for x in range(1, n + 1):
        i = np.arange(x)
        pred[x, :x] = (x - i) ** q - (x - i - 1.0) ** q
        corr[x, 0] = (x - 1.0) ** (q + 1) - (x - 1.0 - q) * x ** q
        j = np.arange(1, x)
        corr[x, 1:x] = ((x - j + 1.0) ** (q + 1) - 2.0 * (x - j) ** (q + 1)
                        + (x - j - 1.0) ** (q + 1))
    return pred / math.gamma(q + 1.0), corr / math.gamma(q + 2.0), 1.0 / math.gamma(q + 2.0)


class FractionalABM:
    """Fractional Adams–Bashforth–Moulton predictor–corrector (PECE) of METHOD.md section 5.

    Solves the Caputo problem D^q y = F(t, y), y(0) = y0 on the grid t_x = x h,
    x = 0..n_steps, for a whole population of initial values at once.

    Parameters
    ----------
    order : float
        q in (0, 1].
    h : float
        Step [s].
    n_steps : int
        Horizon pi.
    """

    def __init__(self, order: float, h: float, n_steps: int):
        if not (0.0 < order <= 1.0):
            raise ValueError(f'order must lie in (0, 1], got {order!r}')
        if not (math.isfinite(h) and h > 0.0):
            raise ValueError(f'h must be > 0, got {h!r}')
        if int(n_steps) != n_steps or n_steps < 1:
            raise ValueError(f'n_steps must be an integer >= 1, got {n_steps!r}')
        self.order = float(order)
        self.n_steps = int(n_steps)
        pred, corr, new = abm_tables(order, n_steps)
        self._unit = (pred, corr, new)
        self.set_step(h)

    def set_step(self, h: float) -> None:
        """Change the step h (rescales the tables; the shape of the tables is unchanged)."""
        scale = float(h) ** self.order
        pred, corr, new = self._unit
        self.h = float(h)
        self.predictor = pred * scale
        self.corrector = corr * scale
        self.corrector_new = new * scale

    def solve(self, rhs: Callable[[int, np.ndarray, bool], np.ndarray],
              y0, f0=None) -> tuple[np.ndarray, np.ndarray]:
        """Integrate over the horizon.

        Parameters
        ----------
        rhs : callable ``rhs(x, y, corrected) -> F``
            F at grid point x for values y (shape of ``y0``); ``corrected`` is False for the
            predictor value and True for the corrected one (a caller may cache the latter).
        y0 : array_like, shape (...)
            Initial values (any population shape).
        f0 : array_like, optional
            F at x = 0; computed by ``rhs(0, y0, True)`` if omitted.

        Returns
        -------
        y : ndarray, shape (..., n_steps + 1)
            y[..., x] ~ y(x h); y[..., 0] = y0.
        F : ndarray, shape (..., n_steps + 1)
            F evaluated at the corrected values.
        """
        y0 = np.asarray(y0, dtype=float)
        n = self.n_steps
        F = np.zeros(y0.shape + (n + 1,))
        Y = np.empty(y0.shape + (n + 1,))
        Y[..., 0] = y0
        F[..., 0] = rhs(0, y0, True) if f0 is None else f0
        for x in range(1, n + 1):
            yp = y0 + F @ self.predictor[x]
            fp = rhs(x, yp, False)
            y = y0 + F @ self.corrector[x] + self.corrector_new * fp
            Y[..., x] = y
            F[..., x] = rhs(x, y, True)
        return Y, F
