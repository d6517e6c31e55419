"""BatchResult.to_pandas reads pandas through the module's lazy stand-in: without pandas it
raises an ImportError that says how to install it."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from pidpbc_pin import batch


def _one_run() -> batch.BatchResult:
    one, col = np.zeros((1, 1)), np.zeros(1)
    return batch.BatchResult(
        status=("success",),
        message=("",),
        q0=one,
        v0=one,
        final_error=one,
        error_norm=col,
        settling_time=col,
        peak_torque=one,
        t_end=col,
        nfev=np.zeros(1, dtype=np.int64),
        wall_time=col,
        cpu_time=col,
    )


def test_to_pandas_without_pandas_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "pandas", None)  # import pandas -> ImportError
    loaded = batch.pd._module
    object.__setattr__(batch.pd, "_module", None)  # as before the first use
    try:
        with pytest.raises(ImportError, match=r"pip install 'pidpbc_pin\[pandas\]'"):
            _one_run().to_pandas()
    finally:
        object.__setattr__(batch.pd, "_module", loaded)


def test_to_pandas_with_pandas_gives_one_row_a_run():
    pytest.importorskip("pandas")
    df = _one_run().to_pandas()
    assert list(df.index) == [0] and df.index.name == "run"
    assert list(df.columns[:3]) == ["status", "converged", "message"]
    assert "error[q0]" in df.columns and "peak_tau[tau0]" in df.columns
