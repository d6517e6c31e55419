"""The Pinocchio plant: the robot that moves, which need not be the controller's model.

The controller keeps its nominal :class:`~pidpbc_pin.Robot`; the motion comes from
``plant`` (the same joints, in the same order and of the same kinds; other masses, lengths,
inertias, springs or gravity), with

.. math::

    M_p(q)\\ddot q + C_p(q, \\dot q)\\dot q + \\nabla V_p(q) + D\\dot q
        = G\\,(\\mathrm{sat}(\\tau) + d(t)),

where :math:`D = \\mathrm{diag}` of the plant URDF's ``<dynamics damping>`` [N s/m] or
[N m s/rad] (Pinocchio reads it into ``model.damping`` but ``pin.aba`` ignores it, so it is
applied here explicitly; ``damping=False`` drops it), :math:`\\mathrm{sat}` clips each
actuated force to ``[-limit, limit]`` (``torque_limits``) and :math:`d(t)` is the matched
disturbance [N] or [N m]. Velocity limits of the plant URDF are reported, never enforced.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, cast

import numpy as np
import pinocchio as pin

from .. import law, validation
from ..errors import ConfigurationError

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from ..protocols import FloatArray
    from ..robot import Robot

    #: A disturbance ``d(t)`` (m,) [N] or [N m]
    _DisturbanceFunction = Callable[[float], ArrayLike]

__all__ = ["Plant", "plant_options"]


def _check_same_joints(nominal: Robot, plant: Robot) -> None:
    for name in ("n", "s", "m", "coordinate_names", "joint_kinds", "generalized_forward_dynamics"):
        if not hasattr(plant, name):
            raise ConfigurationError(
                f"plant must be a pidpbc_pin.Robot, got {type(plant).__name__}"
            )
    a, b = tuple(nominal.coordinate_names), tuple(plant.coordinate_names)
    if a != b or nominal.s != plant.s:
        raise ConfigurationError(
            f"plant {plant.name!r} has coordinates {list(b)} (actuated "
            f"{list(b[plant.s :])}); the controller's model {nominal.name!r} has {list(a)} "
            f"(actuated {list(a[nominal.s :])}): they must be the same joints in the same order"
        )
    diff = [
        f"{j}: {ka} vs {kb}"
        for j, ka, kb in zip(a, nominal.joint_kinds, plant.joint_kinds, strict=True)
        if ka != kb
    ]
    if diff:
        raise ConfigurationError(
            "plant joints differ in kind from the controller's model (model vs plant): "
            + "; ".join(diff)
        )


def _disturbance(value: object, m: int) -> FloatArray | _DisturbanceFunction | None:
    from .options import vector

    if value is None:
        return None
    if callable(value):
        try:
            d0 = np.asarray(value(0.0), dtype=float).reshape(-1)
        except Exception as exc:
            raise ConfigurationError(
                f"disturbance(t) failed at t = 0: {exc}; expected a callable t -> ({m},) [N] "
                "or [N m]"
            ) from exc
        vector(d0, m, "disturbance(0.0)")
        return cast("_DisturbanceFunction", value)
    return vector(np.atleast_1d(cast("ArrayLike", value)), m, "disturbance")  # vector checks


def _noise(value: object, n: int, period: float) -> np.ndarray | None:
    from .options import vector

    if value is None:
        return None
    if period == 0.0:
        raise ConfigurationError(
            "measurement_noise needs control_period: on the continuous controller the "
            "adaptive integrator's trial points would see different noise at the same time; "
            "with a sampling period the noise is one sample per tick, held until the next"
        )
    if isinstance(value, tuple) and len(value) == 2:
        parts = [np.broadcast_to(np.asarray(p, dtype=float), (n,)) for p in value]
        std = np.concatenate(parts)
    else:
        arr = np.asarray(value, dtype=float) if not isinstance(value, (str, bool)) else None
        if arr is None or arr.size not in (1, 2 * n):
            raise ConfigurationError(
                f"measurement_noise must be a std >= 0, a ({2 * n},) array for (q, qdot) or a "
                f"pair (std_q, std_qdot), got {value!r}"
            )
        std = np.broadcast_to(arr.reshape(-1), (2 * n,)) if arr.size == 1 else arr.reshape(-1)
    std = vector(std, 2 * n, "measurement_noise")
    if np.any(std < 0):
        raise ConfigurationError(f"measurement_noise must be >= 0, got {value!r}")
    return std


def _torque_limits(value: object, plant: Robot) -> np.ndarray | None:
    if value is None:
        return None
    s, m = plant.s, plant.m
    if isinstance(value, str):
        if value != "urdf":
            raise ConfigurationError(
                f"torque_limits must be None, 'urdf' or {m} limits > 0, got {value!r}"
            )
        lim = np.asarray(plant.effort_limits, dtype=float)[s:]
        bad = [
            j
            for j, x in zip(plant.coordinate_names[s:], lim, strict=True)
            if not (np.isfinite(x) and x > 0)
        ]
        if bad:
            raise ConfigurationError(
                f"torque_limits='urdf': the URDF of {plant.name!r} gives no finite effort limit "
                f"> 0 for the actuated joint(s) {bad} (effort limits {lim.tolist()})"
            )
        return lim.copy()
    from .options import shown

    invalid = ConfigurationError(
        f"torque_limits must be {m} limits > 0 [N] or [N m] (inf: none) or 'urdf', got "
        f"{shown(value)}"
    )
    if isinstance(value, (bool, np.bool_)):
        raise invalid
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError, OverflowError) as exc:
        raise invalid from exc
    arr = np.broadcast_to(arr, (m,)).copy() if arr.ndim == 0 else arr.reshape(-1)
    if arr.shape != (m,) or np.any(np.isnan(arr)) or np.any(arr <= 0):
        raise invalid
    return arr.copy()


def plant_options(nominal: Robot, kw: dict[str, Any], period: float) -> dict[str, Any]:
    """Validated plant keywords of :func:`~pidpbc_pin.simulate` (see :class:`Plant`)."""
    plant = kw["plant"]
    if plant is None:
        plant = nominal
    elif plant is not nominal:
        _check_same_joints(nominal, plant)
    # None stays None (fresh noise, as default_rng(None)); a Generator is drawn from once
    seed = None if kw["seed"] is None else validation.seed(kw["seed"])
    damping = kw["damping"]
    if not isinstance(damping, (bool, np.bool_)):
        raise ConfigurationError(f"damping must be True or False, got {damping!r}")
    return {
        "plant": plant,
        "damping": bool(damping),
        "disturbance": _disturbance(kw["disturbance"], nominal.m),
        "noise_std": _noise(kw["measurement_noise"], nominal.n, period),
        "seed": seed,
        "torque_limits": _torque_limits(kw["torque_limits"], plant),
    }


class Plant:
    """What moves: ``robot``'s Pinocchio dynamics with damping, saturation and disturbance.

    Args:
        robot: the plant :class:`~pidpbc_pin.Robot`.
        damping: apply the URDF's viscous damping :math:`-D\\dot q`.
        disturbance: constant (m,) or callable ``t -> (m,)`` [N] or [N m], or ``None``.
        torque_limits: (m,) limits [N] or [N m] of the actuated forces, or ``None``.
    """

    def __init__(
        self,
        robot: Robot,
        damping: bool,
        disturbance: FloatArray | _DisturbanceFunction | None,
        torque_limits: np.ndarray | None,
    ) -> None:
        self.robot = robot
        self.n, self.s, self.m = robot.n, robot.s, robot.m
        D = np.asarray(robot.damping_coefficients, dtype=float) if damping else None
        self.D = D if D is not None and np.any(D != 0.0) else None
        fun = callable(disturbance)
        self.disturbance_constant: FloatArray | None = (
            None if disturbance is None or fun else cast("FloatArray", disturbance)
        )
        self.disturbance_function: _DisturbanceFunction | None = (
            cast("_DisturbanceFunction", disturbance) if fun else None
        )
        self.limits = torque_limits
        self._gen = np.zeros(self.n)
        self._fd = robot.generalized_forward_dynamics
        # direct pin.aba on the permuted vectors when the configuration is the coordinates
        self.direct_aba = not robot.has_continuous_joints and not robot.has_springs
        inv = robot.tangent_index
        self.permutation = None if inv is None else (inv, robot.velocity_index)

    @property
    def has_disturbance(self) -> bool:
        return self.disturbance_constant is not None or self.disturbance_function is not None

    def disturbance(self, t: float) -> np.ndarray | None:
        """d(t) (m,) [N] or [N m], or None."""
        if self.disturbance_function is not None:
            return np.asarray(self.disturbance_function(t), dtype=float).reshape(self.m)
        return self.disturbance_constant

    def saturate(self, tau: np.ndarray) -> np.ndarray:
        """The applied force: tau clipped to [-limit, limit] (tau itself without limits)."""
        lim = self.limits
        return tau if lim is None else np.clip(tau, -lim, lim)

    def acceleration(self, t: float, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """qdd (n,) under the applied actuated force ``tau`` (already saturated)."""
        gen = self._gen
        gen[self.s :] = tau
        if self.disturbance_constant is not None:
            gen[self.s :] += self.disturbance_constant
        elif self.disturbance_function is not None:
            gen[self.s :] += cast("FloatArray", self.disturbance(t))  # a function: not None
        force = gen if self.D is None else gen - self.D * v
        if not self.direct_aba:
            return self._fd(q, v, force)
        r = self.robot
        if self.permutation is None:
            return np.array(pin.aba(r.model, r.data, q, v, force))
        inv, idx = self.permutation
        return pin.aba(r.model, r.data, q[inv], v[inv], force[inv])[idx]

    @property
    def plain(self) -> bool:
        """No damping, disturbance or torque limits, and the configuration is the
        coordinates (no springs, nq = nv): the motion is the robot's bare dynamics."""
        return (
            self.direct_aba and self.D is None and not self.has_disturbance and self.limits is None
        )

    def model_acceleration(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """qdd (n,) of the plain plant, solving :math:`M\\ddot q = G\\tau - C\\dot q - \\nabla V`
        by LU of M (``pin.crba``, ``pin.computeCoriolisMatrix``,
        ``pin.computeGeneralizedGravity``) rather than by ``pin.aba``: the acceleration of a
        controller's fused vector field (``model_field``), :func:`pidpbc_pin.law.acceleration`,
        so that the engine's checked evaluation beside it uses the same arithmetic. ``tau``
        (m,) float64."""
        r = self.robot
        H = self.__dict__.get("_model_pack")
        if H is None:
            law.load()
            H = self.__dict__["_model_pack"] = law.pack_model(self.s, r.velocity_index)
        Mu, C, g, spring = r.pinocchio_terms(q, v)
        return law.model_acceleration(Mu, C, g, spring, v, tau, H)
