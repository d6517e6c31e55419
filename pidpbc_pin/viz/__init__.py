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

# The lazy names as type checkers see them (run time: ``__getattr__`` below).
if TYPE_CHECKING:
    from .meshcat import CameraView as CameraView
    from .meshcat import MeshcatUnavailable as MeshcatUnavailable
    from .meshcat import NotSelfContained as NotSelfContained
    from .meshcat import embed as embed
    from .meshcat import external_urls as external_urls
    from .meshcat import fit_camera as fit_camera
    from .meshcat import play as play
    from .meshcat import save_html as save_html
    from .meshcat import static_html as static_html
    from .plots import plot_basin as plot_basin
    from .plots import plot_input as plot_input
    from .plots import plot_lyapunov as plot_lyapunov
    from .plots import plot_positions as plot_positions
    from .plots import plot_sweep as plot_sweep
    from .plots import plot_trajectory as plot_trajectory
    from .plots import plot_velocities as plot_velocities
    from .plots import save_figure as save_figure


__all__ = sorted(_LAZY)


__getattr__ = lazy_getattr(__name__, _LAZY, globals())


def __dir__() -> list[str]:
    return __all__
