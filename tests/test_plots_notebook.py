"""Inside an IPython kernel a pyplot-free Figure still shows as an image.

IPython registers its figure formatter only when pyplot is imported; the plots register
PNG themselves, unless a formatter for Figure is already there (the user's choice: svg,
retina...), and do nothing outside a kernel (a terminal IPython, a script).
"""

from __future__ import annotations

import sys
import types

import matplotlib
import pytest
from matplotlib.figure import Figure

from pidpbc_pin.viz import plots

matplotlib.use("Agg")


class _Formatter:
    def __init__(self, printers: dict) -> None:
        self.type_printers = printers


def _shell(kernel: bool, formatters: dict) -> types.SimpleNamespace:
    shell = types.SimpleNamespace(display_formatter=types.SimpleNamespace(formatters=formatters))
    if kernel:
        shell.kernel = object()
    return shell


@pytest.fixture
def ipython(monkeypatch):
    """A stand-in IPython whose shell is set by the test; the formats selected are kept."""
    selected: list[set[str]] = []
    state = types.SimpleNamespace(shell=None, selected=selected)
    fake = types.ModuleType("IPython")
    fake.get_ipython = lambda: state.shell
    fake.version_info = (9, 0)  # matplotlib's canvas asks (and leaves IPython >= 8.24 alone)
    tools = types.ModuleType("IPython.core.pylabtools")
    tools.select_figure_formats = lambda shell, formats: selected.append(set(formats))
    monkeypatch.setitem(sys.modules, "IPython", fake)
    monkeypatch.setitem(sys.modules, "IPython.core", types.ModuleType("IPython.core"))
    monkeypatch.setitem(sys.modules, "IPython.core.pylabtools", tools)
    return state


def test_a_kernel_without_a_figure_formatter_gets_png(ipython):
    ipython.shell = _shell(True, {"image/png": _Formatter({}), "text/plain": _Formatter({})})
    plots._figure(2.0, 1.0)
    assert ipython.selected == [{"png"}]


def test_a_formatter_the_user_chose_is_left_alone(ipython):
    ipython.shell = _shell(True, {"image/svg+xml": _Formatter({Figure: repr})})
    plots._figure(2.0, 1.0)
    assert ipython.selected == []


@pytest.mark.parametrize("kernel", [False, None])
def test_no_kernel_no_registration(ipython, kernel):
    ipython.shell = None if kernel is None else _shell(False, {})
    plots._figure(2.0, 1.0)
    assert ipython.selected == []
