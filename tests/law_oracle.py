"""A readable NumPy version of the PID-PBC law: the oracle the compiled law
(:mod:`pidpbc_pin.law`) is tested against, not a path of the package.

Every quantity from :meth:`Robot.terms` (M, C, grad V in the paper's order, from Pinocchio)
and NumPy's ``solve``, in the notation of Romero, Donaire, Ortega (Automatica 2018):

.. math::

    X = m_{aa}^{-1} m_{au},\\quad \\Gamma = [(k_a - k_u) X,\\ k_a I],\\quad
    y_d = \\Gamma \\dot q \\ \\text{(13) [yd1]},\\quad
    K = k_e I + K_D \\Gamma M^{-1} G \\ \\text{(15) [bark0]},

    S = K_D (\\Gamma \\ddot q_0 + \\dot\\Gamma \\dot q) \\ \\text{(16) [bfS]},\\quad
    K u = -K_P y_d - K_I z_1 - S \\ \\text{(14) [bark]},\\quad
    k_e u = -K_P y_d - K_I z_1 - K_D a (y_d - z_2) \\ \\text{(17) [appdif]}.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Terms:
    """The law's terms at one state (paper order)."""

    M: np.ndarray
    grad_V: np.ndarray
    X: np.ndarray
    Gamma: np.ndarray
    y_d: np.ndarray
    K: np.ndarray
    S: np.ndarray
    Y: np.ndarray  # M^-1 G
    a: np.ndarray  # M^-1 (-C qdot - grad V)


def terms(robot, ke, ka, ku, KD, q, v, cancel=True) -> Terms:
    """K, S, y_d and what they are built from, at (q, qdot)."""
    t = robot.terms(q, v)
    n, s = robot.n, robot.s
    m = n - s
    M, C, gV = t.M, t.C, t.grad_V
    X = np.linalg.solve(M[s:, s:], M[s:, :s])
    Gamma = np.hstack([(ka - ku) * X, ka * np.eye(m)])
    G = np.vstack([np.zeros((s, m)), np.eye(m)])
    Y = np.linalg.solve(M, G)
    K = ke * np.eye(m) + KD @ Gamma @ Y
    # qdd_0: the acceleration at u = 0 (tau = grad V_a with cancellation, tau = 0 without)
    tau0 = gV[s:] if cancel else np.zeros(m)
    qdd0 = np.linalg.solve(M, G @ tau0 - C @ v - gV)
    Mdot = C + C.T
    Xdot = np.linalg.solve(M[s:, s:], Mdot[s:, :s] - Mdot[s:, s:] @ X)
    Gamma_dot = np.hstack([(ka - ku) * Xdot, np.zeros((m, m))])
    S = KD @ (Gamma @ qdd0 + Gamma_dot @ v)
    a = np.linalg.solve(M, -C @ v - gV)
    return Terms(M, gV, X, Gamma, Gamma @ v, K, S, Y, a)


def torque(robot, gains, KP, KI, KD, q, v, z1, cancel=True):
    """(tau, det K, y_d) of eq. (14) [bark]."""
    T = terms(robot, gains.ke, gains.ka, gains.ku, KD, q, v, cancel)
    u = np.linalg.solve(T.K, -KP @ T.y_d - KI @ z1 - T.S)
    tau = u + T.grad_V[robot.s :] if cancel else u
    return tau, float(np.linalg.det(T.K)), T.y_d


def filtered_torque(robot, gains, KP, KI, KD, a, q, v, z1, z2, cancel=True):
    """tau of eq. (17) [appdif]."""
    T = terms(robot, gains.ke, gains.ka, gains.ku, KD, q, v, cancel)
    u = -(KP @ T.y_d + KI @ z1 + KD @ (a * (T.y_d - z2))) / gains.ke
    return u + T.grad_V[robot.s :] if cancel else u


def gain_closed_form(robot, ke, ka, ku, KD, q):
    """K(q_u) as eq. (15) [bark0] writes it, by the block inverse of M:
    k_e I + K_D (k_a m_aa^-1 + k_u m_aa^-1 m_au (m^s_uu)^-1 m_au^T m_aa^-1)."""
    M = robot.mass_matrix(q)
    s = robot.s
    m_uu, m_au, m_aa = M[:s, :s], M[s:, :s], M[s:, s:]
    A = np.linalg.inv(m_aa)
    m_s = m_uu - m_au.T @ A @ m_au
    inner = ka * A + ku * A @ m_au @ np.linalg.solve(m_s, m_au.T) @ A
    return ke * np.eye(robot.m) + KD @ inner


def tustin(z_prev, y_prev, y, T):
    """z_k = z_{k-1} + T/2 (y_{d,k-1} + y_{d,k})."""
    return z_prev + 0.5 * T * (y_prev + y)
