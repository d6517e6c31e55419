"""Robot.coupling_potential's two quadratures compute one integral.

V_N(q_u) = int_0^1 m_aa^-1 m_au(t q_u) q_u dt (eq. (22) [dotvn]) is evaluated by
Gauss-Legendre rules and, when the 12- and 24-node rules disagree, by adaptive quadrature.
Under A3 m_aa is constant; the pendubot (the two-link arm of Spong 1995 with its shoulder
actuated) fails A3 (m_aa = M_11 depends on the elbow angle), so it tells whether both paths
take m_aa at q_u = 0, as the fast path and the batched signals do. The reference is an
independent scipy.integrate.quad of each component.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import quad

import pidpbc_pin as pp

ARM = Path(__file__).resolve().parent / "data" / "acrobot.urdf"


@pytest.fixture(scope="module")
def pendubot() -> pp.Robot:
    return pp.Robot.from_urdf(ARM, actuated=["shoulder"])


def _reference(robot: pp.Robot, q_u: np.ndarray) -> np.ndarray:
    s = robot.s
    m_aa0 = robot.mass_matrix(np.zeros(robot.n))[s:, s:]

    def component(t: float, i: int) -> float:
        q = np.zeros(robot.n)
        q[:s] = t * q_u
        M = robot.mass_matrix(q)
        return float(np.linalg.solve(m_aa0, M[s:, :s] @ q_u)[i])

    return np.array([quad(component, 0.0, 1.0, args=(i,), epsabs=1e-13)[0] for i in range(robot.m)])


def test_the_pendubot_fails_a3_so_the_paths_can_differ(pendubot):
    s = pendubot.s
    m_aa = [pendubot.mass_matrix(np.array([q2, 0.0]))[s:, s:][0, 0] for q2 in (0.0, 1.5)]
    assert abs(m_aa[0] - m_aa[1]) > 0.1 * abs(m_aa[0])


@pytest.mark.parametrize("q2", [0.4, 2.5, -3.0])
def test_both_quadratures_give_the_integral_with_m_aa_at_zero(pendubot, q2, monkeypatch):
    q_u = np.array([q2])
    ref = _reference(pendubot, q_u)
    np.testing.assert_allclose(pendubot.coupling_potential(q_u), ref, rtol=1e-9, atol=1e-12)
    # rules of 1 and 2 nodes disagree on this integrand: the adaptive quadrature answers
    monkeypatch.setattr(pp.robot, "COUPLING_NODES", (1, 2))
    coarse = np.array(pp.robot._gauss_legendre_01(1))
    assert coarse.shape == (1, 2)  # one (node, weight) pair: the fallback is what is tested
    np.testing.assert_allclose(pendubot.coupling_potential(q_u), ref, rtol=1e-9, atol=1e-12)
