"""Total energy shaping (IDA-PBC) for underactuation degree one, from any URDF.

Interconnection and damping assignment passivity-based control (Ortega, Spong,
Gomez-Estern, Blankenstein, IEEE TAC 2002) in the setting of Acosta, Ortega, Astolfi and
Mahindrakar (IEEE TAC 50(12), 2005): one unactuated coordinate, an inertia matrix that
depends on one coordinate q_r at most, where the kinetic-energy matching PDE becomes an ODE
along q_r, solved numerically here (:mod:`~pidpbc_pin.ida.matching`).

- :class:`IDAPBC`: the controller (the engine's protocol: ``simulate``, ``simulate_many``,
  ``compare``, ``basin_map`` work on it), its Lyapunov function
  :math:`H_d = \\tfrac12 p^\\top M_d^{-1} p + V_d`, linearisation and poles;
- :func:`check_idapbc`: which condition of the setting or of the design fails, by how much
  and where (:class:`IdaReport`).
"""

from __future__ import annotations

from .check import IdaReport, check_idapbc
from .controller import IDAPBC, DiscreteIDAPBC

__all__ = ["IDAPBC", "DiscreteIDAPBC", "IdaReport", "check_idapbc"]
