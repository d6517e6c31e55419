"""Pairing of two computed spectra for comparison in tests.

``np.sort_complex`` orders by real part first: two eigenvalues whose real parts agree to
rounding (a conjugate pair, a double pole of a symmetric robot) come out in an order set by
the last bits, which differ between BLAS kernels. The pairing below does not depend on them:
each eigenvalue of one spectrum is matched to one of the other so that the sum of the
distances is least (an assignment problem).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linear_sum_assignment


def matched(actual: ArrayLike, desired: ArrayLike) -> tuple[NDArray[np.complex128], ...]:
    """``(actual, desired)`` reordered so that entry k of one is the nearest partner of entry
    k of the other (least total |actual_i - desired_j|), both sorted by ``np.sort_complex``
    of ``desired`` for readable messages."""
    a = np.asarray(actual, dtype=complex).ravel()
    d = np.asarray(desired, dtype=complex).ravel()
    if a.shape != d.shape:
        raise AssertionError(f"spectra of sizes {a.size} and {d.size}")
    rows, cols = linear_sum_assignment(np.abs(a[:, None] - d[None, :]))
    a, d = a[rows], d[cols]
    order = np.lexsort((d.imag, d.real))
    return a[order], d[order]
