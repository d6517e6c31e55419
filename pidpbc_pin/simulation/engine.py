"""``simulate``: validate the options, run the closed loop, assemble the :class:`Trajectory`.

Its options beyond the contract's keywords come in three groups (:class:`Solver`,
:class:`Feedback`, :class:`Physics`, defined with their checks in :mod:`.options`)."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

from numpy.typing import ArrayLike

from ..protocols import SeedLike, TorqueLimits
from ..robot import Robot
from .assemble import assemble
from .closed_loop import ClosedLoop, check_initial_law, progress_reporter, run_loop
from .continuous import run_continuous
from .options import KEYWORDS, Feedback, Options, Physics, Solver, make_options
from .protocol import Controller
from .sampled import run_sampled
from .trajectory import Trajectory

__all__ = ["ENGINES", "run_pinocchio", "simulate"]


def run_pinocchio(o: Options) -> Trajectory:
    """The closed loop on the Pinocchio plant (continuous or sampled data)."""
    check_initial_law(o)
    loop = ClosedLoop(o)
    report = progress_reporter(o)
    march = run_sampled if loop.sampled else run_continuous
    status, message, wall = run_loop(loop, lambda: march(loop, report)[0])
    return assemble(loop, status, message, wall)


#: Physics engines by name: ``simulate(..., engine=name)`` calls ``ENGINES[name](options)``.
ENGINES: dict[str, Callable[[Options], Trajectory]] = {"pinocchio": run_pinocchio}


def simulate(
    ctrl: Controller,
    q0: ArrayLike,
    v0: ArrayLike | None = None,
    t_final: float = 10.0,
    setpoints: Iterable[tuple[float, ArrayLike]] | None = (),
    *,
    plant: Robot | None = None,
    torque_limits: TorqueLimits = None,
    engine: str = "pinocchio",
    seed: SeedLike = None,
    progress: Callable[[float, float], None] | None = None,
    solver: Solver | None = None,
    feedback: Feedback | None = None,
    physics: Physics | None = None,
    **deprecated: Any,
) -> Trajectory:
    """Simulate a robot in closed loop with a controller, from (q0, v0).

    ``ctrl`` is any object of the :class:`~pidpbc_pin.simulation.Controller` protocol (a
    :class:`~pidpbc_pin.PIDPBC`, the LQR baseline, a user's class); the engine reaches it only
    through that protocol. For the PID-PBC the closed loop is eq. (1) [lagr] with the actuated
    forces of the controller,

    .. math::

        M(q)\\ddot q + C(q,\\dot q)\\dot q + \\nabla V(q) = G\\,\\tau(q, \\dot q, z_1[, z_2]),
        \\qquad \\dot z_1 = y_d, \\qquad [\\dot z_2 = b (y_d - z_2)],

    with :math:`\\tau` of eqs. (14) [bark], (15) [bark0], (16) [bfS] (or (17) [appdif] for the
    filtered derivative), all evaluated by :mod:`pidpbc_pin.law`. Where the plant is the
    controller's own model without damping, disturbance, torque limits, springs or
    continuous joints (the default run of a :class:`~pidpbc_pin.PIDPBC` or an LQR), the
    engine takes the controller's compiled closed-loop field (``model_field``): the torque
    and :math:`\\ddot q = M^{-1}(G\\tau - C\\dot q - \\nabla V)` in one call, the
    acceleration by a factorisation of Pinocchio's M (:func:`pidpbc_pin.law.acceleration`,
    tested against ``pin.aba`` to 1e-12 relative); otherwise :math:`\\ddot q` comes from
    ``pin.aba`` on the plant and :math:`\\tau` from the controller's ``control``.

    **Set-point changes.** The PID's equilibrium is fixed by the constant :math:`\\kappa` in
    the integrated form of the integrator (eq. (24) [z11]),

    .. math::

        z_1 = k_a q_a + (k_a - k_u) V_N(q_u) + \\kappa,

    which eq. (26) [z10] sets to :math:`\\kappa = -k_a q_a^\\star - (k_a - k_u) V_N(q_u^\\star)` so
    that :math:`u = 0` exactly at :math:`q^\\star` (eq. (27) [uatequ]). :math:`\\dot z_1 = y_d`
    vanishes at every rest configuration, so the integrator alone cannot move the
    equilibrium: a new set point :math:`q^\\star + \\Delta q^\\star` needs :math:`\\kappa`, hence
    :math:`z_1`, to jump by

    .. math::

        \\Delta z_1 = -k_a \\Delta q_a^\\star - (k_a - k_u)\\,[V_N(q_u^\\star + \\Delta q_u^\\star)
        - V_N(q_u^\\star)]

    (``ctrl.integrator_jump``). Without the jump the closed loop keeps regulating to the old
    :math:`q^\\star`. The run is integrated piecewise between changes and the jump applied at
    each; the trajectory then coincides with the static feedback ``form="static"``, where
    :math:`z_1` is replaced by eq. (24) [z11] with the :math:`\\kappa` of the set point in force.

    **Sampled data.** With ``feedback=Feedback(control_period=T)`` the controller runs at the
    instants :math:`t_k = kT` only: it measures :math:`(q, \\dot q)(t_k)`, updates its integrator by
    the trapezoidal (Tustin) rule :math:`z_{1,k} = z_{1,k-1} + \\tfrac T2 (y_{d,k-1} +
    y_{d,k})` (and the filter of eq. (17) [appdif] by its Tustin discretisation), and holds
    :math:`\\tau_k` constant until :math:`t_{k+1}` (zero-order hold), as a digital controller
    on hardware does. A set-point change takes effect (jump of :math:`z_1`) at its instant;
    the held torque changes at the next tick. As T -> 0 the result converges to the
    continuous closed loop (first order in T). A controller without ``sampled_update``
    holds its previous rate instead (forward Euler on its state). Between ticks the plant is
    integrated by the classical fourth-order Runge-Kutta method with the fixed step
    h = min(T, ``max_step``, 1 ms): the held torque makes the vector field smooth within a
    tick and every tick is a step boundary, so the global error is O(h^4) (measured: below
    1e-7 m at T = 4 ms, h = 1 ms on the Sec. 6.2 run, against some 1e-3 for the hold
    itself); one integration per tick, no solver is built per tick. ``method``, ``rtol``
    and ``atol`` apply to the continuous controller only. With sampled data the stop margin
    (det K) is checked at the ticks, where the law is evaluated.

    **Stops.** The run stops, with :attr:`Trajectory.status` and a message naming the time
    and state, when

    - ``"singular_gain"``: :math:`\\det K(q_u)\\,\\mathrm{sign}(\\det K(q_u(0))) / |\\det
      K(q_u(0))|` falls to ``det_threshold``: the control law (eq. (14) [bark]) is becoming
      singular because A5 fails along the motion (disable with
      ``solver=Solver(det_threshold=0)``);
    - ``"left_domain"``: the state left where the controller is defined (an
      :class:`~pidpbc_pin.IDAPBC`'s q_r reaching the end of the interval its matching ODEs
      were solved on: its stop margin falls to ``det_threshold`` of its initial value, or,
      with sampled data, a tick finds q_r outside);
    - ``"diverged"``: :math:`\\max(|q|_\\infty, |\\dot q|_\\infty)` reaches
      ``max_state_norm``;
    - ``"nan"``: the controller or the dynamics returned NaN or inf;
    - ``"integration_failed"``: the scipy integrator could not continue (step size too
      small), or the step budget ``max_steps`` is exhausted, or cannot be met: every
      :data:`~pidpbc_pin.simulation.continuous.PACE_STEPS` (1000) steps the continuous
      run projects the steps it still needs at the mean step of the last 1000; more than
      :data:`~pidpbc_pin.simulation.continuous.PACE_FACTOR` (100) times the steps left
      stops it at once, with the budget and the projection in the message (a stiff loop
      of huge gains, steps of 1e-41 s, says so after 1000 steps instead of spending its
      10**6). A sampled-data run's fixed steps are counted before it starts: more than
      ``max_steps`` is a ConfigurationError.

    **Recorded signals.** The states (t, q, v, xi) are recorded during the run; tau, qdd and
    the controller's diagnostics (PID-PBC: u, z1, z2, y_d, K, det_K, H_d, U) are evaluated on
    first access, vectorised over the samples, with V_N(q_u) taken from the integrated
    z1 (continuous integrator form) or an auxiliary state instead of a quadrature per
    sample (:data:`~pidpbc_pin.simulation.trajectory.LAZY`).

    **Plant.** ``plant`` (default: the controller's own ``robot``) is the robot that moves,
    with the same joints; see :mod:`pidpbc_pin.simulation.plant` for the equation (URDF
    damping applied explicitly, saturation, matched disturbance). **Measurement noise** is
    applied only with a ``control_period``: the controller sees
    :math:`(q + n_q, \\dot q + n_v)(t_k)` with one seeded Gaussian sample per tick, held like
    the torque, while the plant integrates the true state; on the continuous controller an
    adaptive integrator's trial points would sample the noise at arbitrary instants, so it
    is refused there.

    Args:
        ctrl: a controller of the protocol (its set point is the initial one).
        q0: initial configuration (n,) [m]/[rad], order ``robot.coordinate_names``.
        v0: initial velocity (n,) [m/s]/[rad/s]; default zero.
        t_final: final time [s], in (0, 1e9]
            (:data:`~pidpbc_pin.simulation.options.MAX_T_FINAL`: beyond it float64 times
            are spaced more than the smallest step allowed, 1e-6 s).
        setpoints: set-point changes ``[(t_1, q_star_1), (t_2, q_star_2), ...]`` with
            ``0 < t_1 < t_2 < ... < t_final`` [s]; each ``q_star`` is a full configuration
            (n,) or the actuated part (m,) only (the unactuated part is kept). Each must be
            assignable (``ctrl.with_setpoint``, Prop. 2). ``None`` or ``()``: none.
        plant: the :class:`~pidpbc_pin.Robot` that moves (same joint names, order and kinds
            as ``ctrl.robot``); default ``ctrl.robot``.
        torque_limits: ``None``, (m,) limits [N] or [N m] (``inf``: none) or ``"urdf"``
            (the plant's effort limits): the applied torque is clipped;
            :attr:`Trajectory.torque_saturation` counts the saturated samples (ticks with a
            ``control_period``) and gives the peak ratio |tau|/limit of the command.
        engine: ``"pinocchio"`` or ``"mujoco"`` (the URDF simulated by MuJoCo, with a
            ``control_period`` only; physics engines register in ``engine.ENGINES``). Both
            take any ``t_final`` and ``t_eval``: with ``"mujoco"`` the ticks stay at
            :math:`kT`, the physics steps of an interval ending off that grid are shortened
            to land on ``t_final`` (or a set-point time) exactly, and an output time inside
            a physics step is one RK4 step of the partial length from the step's start
            (error O(h^4), the run's own; no interpolation), as the Pinocchio engine's
            samples are (:func:`~pidpbc_pin.simulation.mujoco.run_mujoco`).
        seed: seed of the measurement noise: an integer >= 0, a ``numpy.random.Generator``
            (drawn from once, when the run starts) or a ``numpy.random.SeedSequence``
            (:func:`pidpbc_pin.validation.seed`); ``None``: fresh noise every run.
        progress: ``progress(t, t_final)`` called after integrator steps, at most every 1 %
            of ``t_final``.
        solver: a :class:`~pidpbc_pin.Solver`: ``method``, ``rtol``, ``atol``,
            ``max_step``, the stops ``max_steps``, ``det_threshold``, ``max_state_norm``
            (see Stops), the record ``t_eval``, ``n_out``, ``record_dissipation``;
            ``None``: its defaults (DOP853, rtol 1e-9, atol 1e-11, 1001 samples).
        feedback: a :class:`~pidpbc_pin.Feedback`: ``control_period`` (sampled data, see
            above), ``measurement_noise``, ``form`` (``"integrator"`` or ``"static"``),
            the initial controller state ``xi0`` or ``z1_0``/``z2_0``; ``None``: the
            continuous controller in its own form from ``ctrl.initial_state(q0, v0)``.
        physics: a :class:`~pidpbc_pin.Physics`: ``damping`` (URDF damping applied,
            default True), ``disturbance``, ``joint_limits`` (``"refuse"``, ``"warn"``,
            ``"ignore"``); ``None``: its defaults.
        deprecated: the fields of the three groups as keywords of their own (``rtol=``,
            ``control_period=``, ``damping=``...: :data:`~pidpbc_pin.simulation.options.
            DEPRECATED`), as before this release: they still work, with a
            ``DeprecationWarning`` naming the new spelling, and will be removed in the next
            release. One of them together with its group is a ConfigurationError.

    Returns:
        The :class:`Trajectory`; check :attr:`Trajectory.status`.

    :attr:`Trajectory.velocity_limit` reports |qdot| against the plant URDF's velocity limits
    (count and peak ratio; nothing is enforced).

    Raises:
        ConfigurationError: an object that is not a controller (naming the missing member),
            wrong shapes, NaN or inf in q0, v0, z1_0, z2_0, t_eval, bad t_final,
            tolerances, period, method or form, set-point times not increasing within
            (0, t_final), a plant with other joints, bad plant options, t_final above
            1e9 s, a sampled-data run needing more fixed steps than ``max_steps``, a
            deprecated keyword given together with its group, a group of the wrong class.
        TypeError: a keyword that simulate() does not take.
        SimulationError: a set point that is not assignable, or a control law already
            singular at the initial state.
    """
    kw = {name: value for name, value in locals().items() if name in KEYWORDS}
    # t_final and setpoints ride along in kw (unread there); the warnings name our caller
    opts = make_options(ctrl, q0, v0, t_final, setpoints, kw | deprecated)
    return ENGINES[opts.engine](opts)  # make_options checked the name (ENGINE_NAMES)
