"""Chaotic and hyperchaotic systems, a fixed-step RK4 stepper and Lyapunov exponents.

Every system has the one dynamics signature of the package, ``f(t, x, u, params) -> ndarray``
(METHOD.md section 2). :func:`dynamics` checks its arguments; the ``_rhs`` functions in
:data:`SYSTEMS` are the fast, unchecked path used inside integrators.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Mapping

import numpy as np

Rhs = Callable[[float, np.ndarray, np.ndarray | None, Mapping[str, float]], np.ndarray]


def _hyper_lorenz(t, x, u, p):
    a, b, c, r = p['a'], p['b'], p['c'], p['r']
    x1, x2, x3, x4 = x
    return np.array([a * (x2 - x1) + x4,
                     c * x1 - x2 - x1 * x3,
                     x1 * x2 - b * x3,
                     -x2 * x3 + r * x4])


def _hyper_chen(t, x, u, p):
    a, b, c, d, r = p['a'], p['b'], p['c'], p['d'], p['r']
    x1, x2, x3, x4 = x
    return np.array([a * (x2 - x1) + x4,
                     d * x1 - x1 * x3 + c * x2,
                     x1 * x2 - b * x3,
                     x2 * x3 + r * x4])


def _hyper_lu(t, x, u, p):
    a, b, c, d = p['a'], p['b'], p['c'], p['d']
    x1, x2, x3, x4 = x
    return np.array([a * (x2 - x1) + x4,
                     -x1 * x3 + c * x2,
                     x1 * x2 - b * x3,
                     x1 * x3 + d * x4])


def _lorenz63(t, x, u, p):
    s, r, b = p['sigma'], p['rho'], p['beta']
    x1, x2, x3 = x
    return np.array([s * (x2 - x1), x1 * (r - x3) - x2, x1 * x2 - b * x3])


def _hyper_rossler(t, x, u, p):
    a, b, c, d = p['a'], p['b'], p['c'], p['d']
    x1, x2, x3, x4 = x
    return np.array([-x2 - x3,
                     x1 + a * x2 + x4,
                     b + x1 * x3,
                     -c * x3 + d * x4])


@dataclass(frozen=True)
class ChaoticSystem:
    """One entry of the registry.

    Attributes
    ----------
    name
        Registry key.
    rhs
        Unchecked right-hand side ``f(t, x, u, params)``.
    params
        Default parameters.
    x0
        A default initial condition in the basin of the attractor.
    lyapunov_max
        Literature value of the largest Lyapunov exponent (1/time unit), for tests.
    """

    name: str
    rhs: Rhs
    params: Mapping[str, float]
    x0: tuple[float, ...]
    lyapunov_max: float
    description: str = ''
    dim: int = field(init=False)

    def __post_init__(self):
        object.__setattr__(self, 'dim', len(self.x0))


SYSTEMS: dict[str, ChaoticSystem] = {s.name: s for s in (
    ChaoticSystem('hyper_lorenz', _hyper_lorenz,
                  {'a': 10.0, 'b': 8.0 / 3.0, 'c': 28.0, 'r': -1.0},
                  (-10.0, -6.0, 0.0, 10.0), 0.37,
                  'hyperchaotic Lorenz (Jia 2007); spectrum ~ (0.37, 0.15, 0, -15.2)'),
    ChaoticSystem('hyper_chen', _hyper_chen,
                  {'a': 35.0, 'b': 3.0, 'c': 12.0, 'd': 7.0, 'r': 0.5},
                  (8.0, 6.0, 4.0, 0.0), 0.52,
                  'hyperchaotic Chen (Li, Tang, Chen 2005); spectrum ~ (0.52, 0.12, 0, -26.1)'),
    ChaoticSystem('hyper_lu', _hyper_lu,
                  {'a': 36.0, 'b': 3.0, 'c': 20.0, 'd': 1.0},
                  (5.0, 8.0, -1.0, -3.0), 1.0,
                  'hyperchaotic Lu (Chen, Lu, Lu, Yu 2006); largest exponent ~1.0 (measured)'),
    ChaoticSystem('lorenz63', _lorenz63,
                  {'sigma': 10.0, 'rho': 28.0, 'beta': 8.0 / 3.0},
                  (1.0, 1.0, 1.0), 0.906,
                  'Lorenz 1963; spectrum ~ (0.906, 0, -14.57)'),
    ChaoticSystem('hyper_rossler', _hyper_rossler,
                  {'a': 0.25, 'b': 3.0, 'c': 0.5, 'd': 0.05},
                  (-10.0, -6.0, 0.0, 10.0), 0.11,
                  'hyperchaotic Rossler (Rossler 1979); spectrum ~ (0.11, 0.02, 0, -25)'),
)}


def get_system(name: str) -> ChaoticSystem:
    """Return the registered system ``name`` or raise ValueError listing the known ones."""
    try:
        return SYSTEMS[name]
    except KeyError:
        raise ValueError(f'unknown chaotic system {name!r}; known: {sorted(SYSTEMS)}') from None


def dynamics(name: str, t: float, x, u=None, params: Mapping[str, float] | None = None):
    """Evaluate the right-hand side of system ``name``, checking the arguments.

    Parameters
    ----------
    name
        Registry key (see :data:`SYSTEMS`).
    t
        Time (unused by the autonomous systems, kept for the common signature).
    x : array_like, shape (dim,)
        State.
    u
        Input (unused; the reference systems are autonomous).
    params
        Overrides of the default parameters; unknown names raise ValueError.
    """
    system = get_system(name)
    x = np.asarray(x, dtype=float)
    if x.shape != (system.dim,):
        raise ValueError(f'{name}: state must have shape ({system.dim},), got {x.shape}')
    merged = dict(system.params)
    for key, value in (params or {}).items():
        if key not in merged:
            raise ValueError(f'{name}: unknown parameter {key!r}; known: {sorted(merged)}')
        merged[key] = float(value)
    return system.rhs(t, x, u, merged)


class RK4:
    """Fixed-step classical Runge-Kutta stepper that owns its state.

    Parameters
    ----------
    rhs
        ``f(t, x, u, params)``.
    x0 : array_like
        Initial state.
    dt
        Step (time units of the system).
    params
        Parameters passed to ``rhs``.
    """

    def __init__(self, rhs: Rhs, x0, dt: float, params: Mapping[str, float], t0: float = 0.0):
        if not dt > 0.0:
            raise ValueError(f'dt must be > 0, got {dt!r}')
        self.rhs = rhs
        self.x = np.array(x0, dtype=float)
        self.t = float(t0)
        self.dt = float(dt)
        self.params = dict(params)

    def step(self, u=None) -> np.ndarray:
        """Advance one step and return the new state (a view of the internal array)."""
        f, p, h, t, x = self.rhs, self.params, self.dt, self.t, self.x
        k1 = f(t, x, u, p)
        k2 = f(t + 0.5 * h, x + 0.5 * h * k1, u, p)
        k3 = f(t + 0.5 * h, x + 0.5 * h * k2, u, p)
        k4 = f(t + h, x + h * k3, u, p)
        self.x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        self.t = t + h
        return self.x


def integrate(name: str, x0, dt: float, n_steps: int,
              params: Mapping[str, float] | None = None) -> np.ndarray:
    """Integrate system ``name`` with RK4 and return the trajectory, shape (n_steps+1, dim)."""
    system = get_system(name)
    merged = {**system.params, **(params or {})}
    stepper = RK4(system.rhs, x0, dt, merged)
    out = np.empty((n_steps + 1, system.dim))
    out[0] = stepper.x
    for i in range(n_steps):
        out[i + 1] = stepper.step()
    return out


def largest_lyapunov(name: str, x0=None, dt: float = 0.005, n_steps: int = 100_000,
                     transient_steps: int = 10_000, renorm_every: int = 10,
                     d0: float = 1e-8) -> float:
    """Estimate the largest Lyapunov exponent by the two-trajectory (Benettin) method.

    Returns
    -------
    float
        Exponent in 1/(system time unit).
    """
    system = get_system(name)
    p = dict(system.params)
    x = RK4(system.rhs, system.x0 if x0 is None else x0, dt, p)
    for _ in range(transient_steps):
        x.step()
    direction = np.ones(system.dim) / np.sqrt(system.dim)
    y = RK4(system.rhs, x.x + d0 * direction, dt, p)
    log_sum = 0.0
    n_renorm = 0
    for i in range(1, n_steps + 1):
        x.step()
        y.step()
        if i % renorm_every == 0:
            diff = y.x - x.x
            dist = float(np.linalg.norm(diff))
            log_sum += np.log(dist / d0)
            y.x = x.x + diff * (d0 / dist)
            n_renorm += 1
    return log_sum / (n_renorm * renorm_every * dt)
