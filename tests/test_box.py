"""The helpers both certified-region modules share (pidpbc_pin.analysis._box), each against
an independent oracle: the first torque crossing against the roots of each quadratic
(numpy.roots, row by row), the ray peak against a dense grid of alpha, the face samples
against the faces they were asked for."""

from __future__ import annotations

import numpy as np
import pytest

from pidpbc_pin.analysis._box import Rays, face_samples, first_crossing

GRID_RTOL = 1e-6  # dense grid of 200001 points on [0, alpha_max]: a vertex is missed by ~1e-10


def _crossing_by_roots(
    c: np.ndarray, beta: np.ndarray, gamma: np.ndarray, limit: np.ndarray
) -> float:
    """The smallest alpha >= 0 where some |c_i + beta_i alpha + gamma_i alpha^2| reaches
    limit_i, from numpy.roots of each of the 2 m quadratics (0 when already there)."""
    if np.any(np.abs(c) >= limit):
        return 0.0
    roots = [
        x.real
        for i in range(len(c))
        if np.isfinite(limit[i])
        for b in (limit[i], -limit[i])
        for x in np.roots(np.trim_zeros([gamma[i], beta[i], c[i] - b], "f") or [1.0])
        if abs(x.imag) <= 1e-12 * max(1.0, abs(x.real)) and x.real >= 0.0
    ]
    return float(min(roots, default=np.inf))


def _quadratics(seed: int, N: int = 200, m: int = 2) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    c = rng.normal(0.0, 1.0, (N, m))
    beta = rng.normal(0.0, 2.0, (N, m))
    gamma = rng.normal(0.0, 2.0, (N, m))
    gamma[::7, 0] = 0.0  # linear components
    beta[::11, 1] = 0.0  # pure quadratics
    return c, beta, gamma


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_first_crossing_is_the_smallest_nonnegative_root(seed: int) -> None:
    c, beta, gamma = _quadratics(seed)
    limit = np.array([1.5, np.inf if seed == 2 else 2.5])
    got = first_crossing(c, beta, gamma, limit)
    want = np.array([_crossing_by_roots(*row, limit) for row in zip(c, beta, gamma, strict=True)])
    assert np.array_equal(np.isinf(got), np.isinf(want)), f"seed {seed}"
    fin = np.isfinite(want)
    np.testing.assert_allclose(got[fin], want[fin], rtol=1e-9, atol=1e-12, err_msg=f"seed {seed}")
    assert np.any(fin & (want > 0)) and np.any(want == 0.0)  # both cases are exercised


def test_ray_peak_is_the_maximum_over_the_ray() -> None:
    c, beta, gamma = _quadratics(3, N=40)
    N = len(c)
    Vd = np.linspace(0.0, 1.0, N)
    Vd[::5] = np.inf  # samples outside the set where the conditions hold
    kinetic = np.linspace(0.5, 2.0, N)
    rays = Rays(np.zeros((N, 2)), np.zeros((N, 2)), Vd, kinetic, c, beta, gamma)
    level = 1.5
    got = rays.peak(level)
    below = Vd < level
    amax = np.sqrt((level - Vd[below]) / kinetic[below])
    a = np.linspace(0.0, 1.0, 200001)[None, :, None] * amax[:, None, None]
    tau = c[below, None] + beta[below, None] * a + gamma[below, None] * a**2
    want = np.abs(tau).max(axis=(0, 1))
    assert got is not None
    np.testing.assert_allclose(got, want, rtol=GRID_RTOL)
    assert rays.peak(0.0) is None  # no sample below the level
    # a ray whose peak is inside: tau = 2 alpha - alpha^2 on [0, 2] is 0 at both ends, 1 at 1
    one = Rays(
        np.zeros((1, 2)), np.zeros((1, 2)), np.zeros(1), np.array([0.25]),
        np.array([[0.0, 0.5]]), np.array([[2.0, 0.0]]), np.array([[-1.0, 0.0]]),
    )  # fmt: skip
    np.testing.assert_allclose(one.peak(1.0), [1.0, 0.5], rtol=1e-15)


def test_face_samples_lie_on_the_faces_asked_for() -> None:
    lo, hi = np.array([-1.0, 0.0, 2.0]), np.array([1.0, 3.0, 5.0])
    qs, which = face_samples(np.random.default_rng(0), lo, hi, 60)
    assert np.array_equal(np.bincount(which), np.full(6, 10))  # spread evenly over all faces
    i = which // 2
    on = np.where(which % 2 == 0, lo[i], hi[i])
    assert np.array_equal(qs[np.arange(60), i], on)
    assert np.all((qs >= lo) & (qs <= hi))
    qs, which = face_samples(np.random.default_rng(0), lo, hi, 9, faces=[1, 4])
    assert set(which.tolist()) == {1, 4}
    assert np.all(qs[which == 1, 0] == hi[0]) and np.all(qs[which == 4, 2] == lo[2])
