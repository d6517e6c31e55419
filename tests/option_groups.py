"""Test helper: simulate() keywords written with the deprecated names, in their groups.

``grouped({"n_out": 5, "t_final": 1.0})`` is ``{"solver": Solver(n_out=5), "t_final": 1.0}``:
the tables of bad values keep one keyword a row, and each group is made where the test calls
``grouped`` (inside its ``pytest.raises``), so a bad field raises as its group is made.
"""

from __future__ import annotations

from typing import Any

from pidpbc_pin.simulation.options import DEPRECATED, GROUPS


def grouped(kw: dict[str, Any]) -> dict[str, Any]:
    """``kw`` with every field of a group (an old keyword's name) moved into its group."""
    out = {k: v for k, v in kw.items() if k not in DEPRECATED}
    fields: dict[str, dict[str, Any]] = {}
    for key, value in kw.items():
        if key in DEPRECATED:
            fields.setdefault(DEPRECATED[key], {})[key] = value
    out.update({group: GROUPS[group](**f) for group, f in fields.items()})
    return out
