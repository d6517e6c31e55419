"""Figures and 3-D playback of closed-loop trajectories.

``pidpbc_pin.viz.plots`` draws the paper's time histories with matplotlib;
``pidpbc_pin.viz.meshcat`` plays a trajectory in a MeshCat viewer or writes it to a
self-contained HTML animation. Both import their heavy dependencies only when a function is
called, so ``import pidpbc_pin.viz`` is cheap.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .._lazy import lazy_getattr

_LAZY = {
    "plot_basin": "plots",
    "plot_input": "plots",
    "plot_lyapunov": "plots",
    "plot_positions": "plots",
    "plot_sweep": "plots",
    "plot_trajectory": "plots",
    "plot_velocities": "plots",
    "save_figure": "plots",
    "CameraView": "meshcat",
    "MeshcatUnavailable": "meshcat",
    "NotSelfContained": "meshcat",
    "embed": "meshcat",
    "fit_camera": "meshcat",
    "external_urls": "meshcat",
    "play": "meshcat",
    "save_html": "meshcat",
    "static_html": "meshcat",
}

# The lazy names as type checkers see them (run time: ``__getattr__`` below): each
# module's ``__all__``.
if TYPE_CHECKING:
    from .meshcat import *  # noqa: F403
    from .plots import *  # noqa: F403


__all__ = sorted(_LAZY)


__getattr__ = lazy_getattr(__name__, _LAZY, globals())


def __dir__() -> list[str]:
    return __all__
