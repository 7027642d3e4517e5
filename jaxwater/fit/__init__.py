"""Fitting: tune spring and damping (and force_offset, dt) to a target settling look.

``jaxwater.fit.fit("fitting/jelly.toml")`` loads a target look, fits it with optimistix
(closed-form discrete start, Levenberg-Marquardt on smooth surrogates, NelderMead polish on
the exact metrics) and returns a `FitResult`; ``jaxwater fit TARGET.toml`` does the same from
the shell. See ``fitting/README.md``.

One concept per module: ``_settling`` (the scripted tests and their probe curve),
``_curve_metrics`` (metrics of a curve in JAX, exact and smooth), ``_targets`` (target looks
from TOML), ``_frames`` (looks given as frames: a clip or a picture of the pool, and
`save_look` to make one), ``_fit_frames`` (`fit_frames`: spring and damping from frames),
``_closed_form`` (the start), ``_solve`` (the optimistix solve), ``_result``
(`FitResult`, its table and JSON), ``_looks`` (where the shipped looks are), ``_plot``,
``_cache`` (JAX's persistent compilation cache), ``_sweep`` (look atlases: `sweep` over a
parameter grid, sharded over every device JAX sees) and ``_cli``.

Names load on first use (``jaxwater fit --help`` and the CLI parser stay light: optimistix,
scipy and matplotlib are imported only when a fit or a plot runs).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

# submodule -> the names it defines, re-exported lazily (see __getattr__)
_MODULES = {
    "_cache": ("enable_compilation_cache",),
    "_closed_form": ("closed_form_metrics", "closed_form_start", "discrete_from_poles", "poles"),
    "_curve_metrics": ("METRICS", "exact_metrics", "smooth_metrics"),
    "_frames": ("FrameTarget", "read_clip", "render_look", "save_look"),
    "_fit_frames": ("FrameFitResult", "fit_frames", "save_frame_result"),
    "_looks": ("looks_folder",),
    "_plot": ("landscape", "plot_curve", "plot_landscape", "plot_result"),
    "_result": ("FitResult", "save_result"),
    "_settling": (
        "TEST_KINDS",
        "SettlingTest",
        "depth_under_body",
        "probe_curve",
        "probe_curve_np",
    ),
    "_solve": ("fit", "fit_batch"),
    "_sweep": ("Atlas", "grid_axes", "load_atlas", "load_sweep", "sweep"),
    "_targets": ("PARAMS", "TOLERANCES", "Target", "load_curve", "load_target", "target_from_dict"),
    "_waves": ("fit_surface",),
}
_EXPORTS = {name: "." + mod for mod, names in _MODULES.items() for name in names}
__all__ = sorted(_EXPORTS)

if TYPE_CHECKING:  # static tools see the real names (re-exported through __all__)
    from ._cache import enable_compilation_cache  # noqa: F401
    from ._closed_form import closed_form_metrics, closed_form_start, discrete_from_poles, poles  # noqa: F401
    from ._curve_metrics import METRICS, exact_metrics, smooth_metrics  # noqa: F401
    from ._fit_frames import FrameFitResult, fit_frames, save_frame_result  # noqa: F401
    from ._frames import FrameTarget, read_clip, render_look, save_look  # noqa: F401
    from ._looks import looks_folder  # noqa: F401
    from ._plot import landscape, plot_curve, plot_landscape, plot_result  # noqa: F401
    from ._result import FitResult, save_result  # noqa: F401
    from ._settling import TEST_KINDS, SettlingTest, depth_under_body, probe_curve, probe_curve_np  # noqa: F401
    from ._solve import fit, fit_batch  # noqa: F401
    from ._sweep import Atlas, grid_axes, load_atlas, load_sweep, sweep  # noqa: F401
    from ._targets import PARAMS, TOLERANCES, Target, load_curve, load_target, target_from_dict  # noqa: F401
    from ._waves import fit_surface  # noqa: F401


def __getattr__(name: str):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name], __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
