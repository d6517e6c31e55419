"""Type aliases of the analysis layer's inputs (for annotations; nothing is checked here),
and :func:`fields_of`, the plain entries of the results' ``to_dict``.

All arrays are NumPy float64 once validated, coordinates in the paper's order q = (q_u, q_a).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TypeAlias

import numpy as np
from numpy.typing import ArrayLike

from ..protocols import DomainLike  # one alias of the configuration box as given

__all__ = ["Box", "DomainLike", "GridLike", "NoiseLike", "fields_of"]

#: A validated configuration box (lower, upper): two read-only float64 arrays (n,) [rad]/[m].
Box: TypeAlias = tuple[np.ndarray, np.ndarray]

#: The initial configurations of a basin map [rad]/[m]: ``{joint: values}`` over one or two
#: coordinates (the others at q*), or an (N, n) array of configurations.
GridLike: TypeAlias = Mapping[str, ArrayLike] | ArrayLike

#: Standard deviation of sensor noise: one number for q and qdot, or a pair
#: (std_q [rad]/[m], std_qdot [rad/s]/[m/s]).
NoiseLike: TypeAlias = float | Sequence[float]


def fields_of(obj: object, *names: str) -> dict[str, object]:
    """``{name: obj.name}`` for the attributes ``names``, in that order (the entries of a
    result's ``to_dict`` that are its attributes under their own names)."""
    return {name: getattr(obj, name) for name in names}
