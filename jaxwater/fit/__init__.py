"""Fitting: tune spring and damping (and force_offset, dt) to a target settling look.

``jaxwater.fit.fit("fitting/jelly.toml")`` loads a target look, fits it with optimistix
(closed-form discrete start, Levenberg-Marquardt on smooth surrogates, NelderMead polish on
the exact metrics) and returns a `FitResult`; ``jaxwater fit TARGET.toml`` does the same from
the shell. See ``fitting/README.md``.

One concept per module: ``_settling`` (the scripted tests and their probe curve),
``_curve_metrics`` (metrics of a curve in JAX, exact and smooth), ``_targets`` (target looks
from TOML), ``_frames`` (looks given as frames: a clip or a picture of the pool, and
`save_look` to make one), ``_look`` (`fit_frames`: spring and damping from frames),
``_closed_form`` (the start), ``_solve`` (the optimistix solve), ``_result``
(`FitResult`, its table and JSON), ``_looks`` (where the shipped looks are), ``_plot``,
``_cache`` (JAX's persistent compilation
cache) and ``_cli``.

Names load on first use (``jaxwater fit --help`` and the CLI parser stay light: optimistix,
scipy and matplotlib are imported only when a fit or a plot runs).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

# name -> submodule that defines it (re-exported lazily, see __getattr__)
_EXPORTS = {
    "enable_compilation_cache": "._cache",
    "closed_form_metrics": "._closed_form",
    "closed_form_start": "._closed_form",
    "discrete_from_poles": "._closed_form",
    "poles": "._closed_form",
    "METRICS": "._curve_metrics",
    "exact_metrics": "._curve_metrics",
    "smooth_metrics": "._curve_metrics",
    "FrameTarget": "._frames",
    "read_clip": "._frames",
    "render_look": "._frames",
    "save_look": "._frames",
    "FrameFitResult": "._look",
    "fit_frames": "._look",
    "save_frame_result": "._look",
    "looks_folder": "._looks",
    "FitResult": "._result",
    "save_result": "._result",
    "fit": "._solve",
    "fit_batch": "._solve",
    "fit_surface": "._waves",
    "landscape": "._plot",
    "plot_curve": "._plot",
    "plot_landscape": "._plot",
    "plot_result": "._plot",
    "KINDS": "._settling",
    "SettlingTest": "._settling",
    "depth_under_body": "._settling",
    "probe_curve": "._settling",
    "probe_curve_np": "._settling",
    "PARAMS": "._targets",
    "TOLERANCES": "._targets",
    "Target": "._targets",
    "load_curve": "._targets",
    "load_target": "._targets",
    "target_from_dict": "._targets",
}

__all__ = sorted(_EXPORTS)

if TYPE_CHECKING:  # static tools see the real names
    from ._cache import enable_compilation_cache as enable_compilation_cache
    from ._closed_form import closed_form_metrics as closed_form_metrics
    from ._closed_form import closed_form_start as closed_form_start
    from ._closed_form import discrete_from_poles as discrete_from_poles
    from ._closed_form import poles as poles
    from ._curve_metrics import METRICS as METRICS
    from ._curve_metrics import exact_metrics as exact_metrics
    from ._curve_metrics import smooth_metrics as smooth_metrics
    from ._frames import FrameTarget as FrameTarget
    from ._frames import read_clip as read_clip
    from ._frames import render_look as render_look
    from ._frames import save_look as save_look
    from ._look import FrameFitResult as FrameFitResult
    from ._look import fit_frames as fit_frames
    from ._look import save_frame_result as save_frame_result
    from ._looks import looks_folder as looks_folder
    from ._plot import landscape as landscape
    from ._plot import plot_curve as plot_curve
    from ._plot import plot_landscape as plot_landscape
    from ._plot import plot_result as plot_result
    from ._result import FitResult as FitResult
    from ._result import save_result as save_result
    from ._settling import KINDS as KINDS
    from ._settling import SettlingTest as SettlingTest
    from ._settling import depth_under_body as depth_under_body
    from ._settling import probe_curve as probe_curve
    from ._settling import probe_curve_np as probe_curve_np
    from ._solve import fit as fit
    from ._solve import fit_batch as fit_batch
    from ._targets import PARAMS as PARAMS
    from ._targets import TOLERANCES as TOLERANCES
    from ._targets import Target as Target
    from ._targets import load_curve as load_curve
    from ._targets import load_target as load_target
    from ._targets import target_from_dict as target_from_dict


def __getattr__(name: str):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name], __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
