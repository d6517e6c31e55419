"""Ctrl-C while the progress bar of ``pidpbc simulate`` is being made: its line is ended.

tqdm's constructor draws the bar's first line before it returns; a SIGINT that lands in
between (likely on a loaded machine, where the run has not gone past 0 % yet) left the
line open, so the one-line interruption message was glued to the bar.
"""

from __future__ import annotations

import sys

import pytest
import tqdm as tqdm_module

from pidpbc_pin import cli


def test_ctrl_c_inside_the_bars_constructor_still_ends_its_line(monkeypatch, capsys):
    def drawn_then_interrupted(*args, **kwargs):
        sys.stderr.write("\rsimulate [          ]   0% t = 0.00 / 10 s")
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "_stderr_is_a_terminal", lambda: True)
    monkeypatch.setattr(tqdm_module, "tqdm", drawn_then_interrupted)
    with pytest.raises(KeyboardInterrupt), cli._Progress("simulate", enabled=True) as progress:
        progress(0.0, 10.0)
    err = capsys.readouterr().err
    assert err.endswith("10 s\n"), repr(err)


def test_no_bar_no_line(monkeypatch, capsys):
    monkeypatch.setattr(cli, "_stderr_is_a_terminal", lambda: True)
    with pytest.raises(KeyboardInterrupt), cli._Progress("simulate", enabled=True):
        raise KeyboardInterrupt
    assert capsys.readouterr().err == ""
