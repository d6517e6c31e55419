"""Shared fixtures: the bundled robots and the Sec. 6.2 controllers many modules use, a seeded
random generator, smooth random inputs, open-loop simulation.

The robots and controllers are module-scoped: each test module gets its own (a test may
change a robot's springs or a controller's caches without reaching another module).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import pidpbc_pin as pp

SEED = 20180401


# ---------------------------------------------------------------------------- robots
@pytest.fixture(scope="module")
def incline() -> pp.Robot:
    """The inclined cart-pendulum of Sec. 6.2 of Romero et al. 2018 (bundled model)."""
    return pp.load_model(pp.SEC_6_2.model)


@pytest.fixture(scope="module")
def robot() -> pp.Robot:
    """The inclined cart-pendulum again, under the name the engine's tests use."""
    return pp.load_model(pp.SEC_6_2.model)


@pytest.fixture(scope="module")
def crane() -> pp.Robot:
    """The overhead crane (4 DOF, 2 actuated; bundled model)."""
    return pp.load_model("overhead_crane")


# ---------------------------------------------------------------------------- controllers
@pytest.fixture(scope="module")
def ctrl(robot: pp.Robot) -> pp.PIDPBC:
    """The PID-PBC of Sec. 6.2 (the paper's gains, q* = 0) on :func:`robot`."""
    return pp.SEC_6_2.controller(robot)


@pytest.fixture(scope="module")
def paper(incline: pp.Robot) -> pp.PIDPBC:
    """The PID-PBC of Sec. 6.2 (the paper's gains, q* = 0) on :func:`incline`."""
    return pp.SEC_6_2.controller(incline)


@pytest.fixture(scope="module")
def lqr(incline: pp.Robot) -> pp.LQR:
    """``pp.LQR`` at q* = 0 on :func:`incline` (default weights)."""
    return pp.LQR(incline, np.zeros(2))


@pytest.fixture
def rng() -> np.random.Generator:
    """A NumPy generator with a fixed seed, fresh for every test."""
    return np.random.default_rng(SEED)


def sum_of_sines(
    rng: np.random.Generator, m: int, amplitude: np.ndarray | float, terms: int = 3
) -> Callable[[float], np.ndarray]:
    """tau(t) = sum_k a_k sin(w_k t + phi_k) per channel, random a, w in [0.5, 4] rad/s, phi."""
    amp = np.broadcast_to(np.asarray(amplitude, dtype=float), (m,))
    a = rng.uniform(-1.0, 1.0, (terms, m)) * amp / terms
    w = rng.uniform(0.5, 4.0, (terms, m))
    phi = rng.uniform(0.0, 2 * np.pi, (terms, m))

    def tau(t: float) -> np.ndarray:
        return np.sum(a * np.sin(w * t + phi), axis=0)

    return tau


@dataclass
class OpenLoop:
    """An open-loop motion: samples t (N,), q (N, n), v (N, n) and quadratures w (N, k)."""

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    w: np.ndarray
    nfev: int


def simulate_open_loop(
    robot,
    q0,
    v0,
    tau: Callable[[float], np.ndarray],
    t_final: float,
    *,
    quadratures: Callable[[float, np.ndarray, np.ndarray, np.ndarray], np.ndarray] | None = None,
    n_quad: int = 0,
    rtol: float = 1e-10,
    atol: float = 1e-12,
    samples: int = 201,
) -> OpenLoop:
    """Integrate M qdd + C qd + grad V = G tau with ``solve_ivp`` (DOP853).

    ``quadratures(t, q, v, tau) -> (n_quad,)`` are integrated along with the state, so
    integrals like int u^T y dt carry the integrator's accuracy.
    """
    n = robot.n

    def rhs(t, x):
        q, v = x[:n], x[n : 2 * n]
        u = tau(t)
        qdd = robot.forward_dynamics(q, v, u)
        extra = quadratures(t, q, v, u) if quadratures is not None else np.zeros(0)
        return np.concatenate([v, qdd, extra])

    x0 = np.concatenate([np.asarray(q0, float), np.asarray(v0, float), np.zeros(n_quad)])
    t_eval = np.linspace(0.0, t_final, samples)
    sol = solve_ivp(rhs, (0.0, t_final), x0, method="DOP853", rtol=rtol, atol=atol, t_eval=t_eval)
    assert sol.success, f"{robot.name}: solve_ivp failed: {sol.message}"
    X = sol.y.T
    return OpenLoop(sol.t, X[:, :n], X[:, n : 2 * n], X[:, 2 * n :], sol.nfev)


@pytest.fixture
def open_loop() -> Callable[..., OpenLoop]:
    """:func:`simulate_open_loop`, as a fixture."""
    return simulate_open_loop


@pytest.fixture
def smooth_input() -> Callable[..., Callable[[float], np.ndarray]]:
    """:func:`sum_of_sines`, as a fixture."""
    return sum_of_sines
