"""What a fit found: `FitResult`, checked on a fresh rollout, with its table, plot and JSON.

Part of `jaxwater.fit`. The solver (`_solve`) hands over the parameters it reached; here they
are rolled out again (`probe_curve_np`) and measured with `jaxwater.metrics`, so a result
never reports what only the solver's surrogates saw.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import metrics as exact
from .._io import write_json
from .._water import WaterParams
from ._settling import probe_curve_np
from ._targets import _SETTLE_MARGIN, Target

__all__ = ["FitResult", "checked_result", "save_result"]

# Metrics measured against the resting depth (the mean of the curve's last 5 %): on a curve
# that has not settled within the duration that depth is not the rest, so they mean nothing.
NEEDS_SETTLED = ("sag", "overshoot", "settling_time", "period")
# A free parameter within this fraction of its log box from a bound is reported as stuck.
STUCK = 0.01


def _version() -> str:
    from .. import __version__

    return __version__


@dataclass
class FitResult:
    """What a fit found.

    Attributes:
        target: the `Target`.
        params: all four water parameters {spring, damping, force_offset, dt} reached.
        metrics: exact metrics (`jaxwater.metrics`) of a fresh rollout of ``params``.
        wanted: the target's metrics (empty for a curve target).
        reached: {metric: within tolerance} for each wanted metric.
        residual: max |metric error| / tolerance (metric targets) or the RMS curve residual
            as a fraction of the curve's peak (curve targets).
        loss: what the fit minimised, on the fresh rollout: sum of (error / tolerance)^2
            (metric targets) or residual^2 (curve targets); "closest" means lowest loss.
        success: every wanted metric (or the curve) reached.
        result: the last optimistix stage's result ("successful", ...).
        message: one line for people, saying what was or was not reached.
        start: the start of the free parameters that gave this result.
        curve: (t, depth) of the fresh rollout, float64.
        solver: stage details (steps and results of LM and NelderMead).
        seconds: wall time of the fit, compile included.
        settled: the fresh curve settles within the duration (its settling time is finite
            and at most 0.8 x duration); if not, no metric measured against the resting
            depth (sag, overshoot, settling_time, period) counts as reached.
        stuck: {free parameter: "lower" | "upper"} for those at a bound of their box (within
            1 % of its log width): the bound, not the target, decided them.
        warnings: the target's warnings (e.g. more metrics than free parameters).
    """

    target: Target
    params: dict[str, float]
    metrics: dict[str, float]
    wanted: dict[str, float]
    reached: dict[str, bool]
    residual: float
    success: bool
    result: str
    message: str
    start: dict[str, float]
    curve: tuple[np.ndarray, np.ndarray]
    loss: float = math.inf
    solver: dict[str, Any] = field(default_factory=dict)
    seconds: float = 0.0
    settled: bool = True
    stuck: dict[str, str] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()

    @property
    def water_params(self) -> WaterParams:
        """The fitted parameters as `WaterParams`."""
        return WaterParams(**self.params)

    def to_json(self) -> dict[str, Any]:
        """The JSON-ready record (what `save_result` writes)."""
        tg = self.target
        return {
            "jaxwater_version": _version(),
            "target": {
                "name": tg.name,
                "file": tg.path.name if tg.path is not None else None,
                "spec": tg.raw,
            },
            "success": bool(self.success),
            "result": self.result,
            "message": self.message,
            "params": self.params,
            "free": {k: list(v) for k, v in tg.free.items()},
            "start": self.start,
            "wanted": self.wanted,
            "metrics": self.metrics,
            "sides": dict(tg.sides),
            "errors": {k: tg.error(k, self.metrics[k]) for k in self.wanted},
            "tolerances": {k: tg.tolerance(k) for k in self.wanted},
            "reached": self.reached,
            "residual": self.residual,
            "loss": self.loss,
            "residual_kind": "rms/peak" if tg.curve is not None else "max |error|/tolerance",
            "settled": bool(self.settled),
            "stuck": dict(self.stuck),
            "warnings": list(self.warnings),
            "solver": self.solver,
            "seconds": round(self.seconds, 3),
        }

    def table(self) -> str:
        """A small text table: parameters, then each metric wanted vs reached."""
        lines = [f"target {self.target.name}: {'reached' if self.success else 'NOT reached'}"]

        def tag(k):
            if k not in self.target.free:
                return ""
            if k in self.stuck:
                side = self.stuck[k]
                bound = self.target.free[k][0 if side == "lower" else 1]
                return f" (free, STUCK at its {side} bound {bound:g})"
            return " (free)"

        lines.append(
            "  params: " + ", ".join(f"{k} {v:.5g}{tag(k)}" for k, v in self.params.items())
        )
        lines.append(f"  {'metric':<14} {'wanted':>10} {'reached':>10} {'tol':>8}  ok")
        for k in self.wanted or ("sag", "peak", "overshoot", "settling_time", "period"):
            got = self.metrics[k]
            if k in self.wanted:
                ok = "yes" if self.reached[k] else "NO"
                side = {"max": "<= ", "min": ">= "}.get(self.target.sides.get(k), "")
                want = f"{side + format(self.wanted[k], '.4g'):>10}"
                tol = f"{self.target.tolerance(k):>8.3g}"
            else:
                ok, want, tol = "", f"{'-':>10}", f"{'-':>8}"
            lines.append(f"  {k:<14} {want} {got:>10.4g} {tol}  {ok}")
        kind = "rms/peak" if self.target.curve is not None else "max |err|/tol"
        if not self.settled:
            lines.append(
                f"  the curve does not settle within the duration ({self.target.test.duration:g}"
                " s): no metric measured against its resting depth counts as reached"
            )
        lines.append(f"  residual ({kind}) {self.residual:.4g}; solver: {self.result}")
        lines.append(f"  {self.message}")
        lines += [f"  warning: {w}" for w in self.warnings]
        return "\n".join(lines)

    def plot(self, path=None, landscape: bool = True):
        """Target vs achieved curve (and the landscape); a matplotlib Figure (shown inline in
        notebooks), also written to ``path`` as PNG when given."""
        from ._plot import plot_result

        return plot_result(self, path=path, landscape=landscape)


def _check_metrics(t, y) -> dict[str, float]:
    m = exact.curve_metrics(t, y)
    m["settling_time_sampled"] = m["settling_time"]
    m["settling_time"] = exact.settling_time(t, y, interpolate=True)
    return m


def _stuck(target: Target, params) -> dict[str, str]:
    out = {}
    for k, (lo, hi) in target.free.items():
        if params[k] <= lo * (hi / lo) ** STUCK:
            out[k] = "lower"
        elif params[k] >= lo * (hi / lo) ** (1.0 - STUCK):
            out[k] = "upper"
    return out


def _message(target: Target, params, metrics, reached, residual, success, settled=True) -> str:
    if target.curve is not None:
        if success:
            return f"curve matched: RMS residual {residual:.3g} of its peak"
        msg = (
            f"curve not matched inside the bounds: RMS residual {residual:.3g} of its peak "
            f"(tolerance {target.curve_tolerance:g})"
        )
    else:
        parts = []
        for k, ok in reached.items():
            if not ok:
                side = {"max": "at most ", "min": "at least "}.get(target.sides.get(k), "")
                parts.append(
                    f"{k} wanted {side}{target.metrics[k]:.4g}, closest reachable "
                    f"{metrics[k]:.4g} (tolerance {target.tolerance(k):.3g})"
                )
        msg = "target not reachable inside the bounds: " + "; ".join(parts)
        if not settled:
            msg += " (the curve does not settle within the duration)"
    edges = [
        f"{k} stuck at its {side} bound {target.free[k][0 if side == 'lower' else 1]:g}"
        for k, side in _stuck(target, params).items()
    ]
    if success:
        msg = "every wanted metric reached within tolerance"
        return msg + (" (" + ", ".join(edges) + ")" if edges else "")
    if edges:
        msg += " (" + ", ".join(edges) + ")"
    return msg + "; returning the closest reachable look"


def checked_result(
    target: Target, free: dict[str, float], start: dict[str, float], result: str, solver: dict
) -> FitResult:
    """The `FitResult` of the free parameters ``free`` that a solve reached, measured on a
    fresh rollout with the exact metrics.

    Args:
        target: the `Target`.
        free: {name: value} of each free parameter.
        start: the start the solve began from.
        result: the last solver stage's result name.
        solver: stage details to keep (steps, results).
    """
    params = target.params_dict(free)
    t, y = probe_curve_np(target.test, WaterParams(**params))
    m = _check_metrics(t, y)
    settle = m["settling_time"]
    settled = bool(math.isfinite(settle) and settle <= _SETTLE_MARGIN * target.test.duration)
    reached = {
        k: bool(target.reached(k, m[k]) and (settled or k not in NEEDS_SETTLED))
        for k in target.metrics
    }
    if target.curve is None:
        errs = [abs(target.error(k, m[k])) / target.tolerance(k) for k in target.metrics]
        if not settled:  # an unsettled curve's resting-depth metrics count as missed
            errs += [math.inf for k in target.metrics if k in NEEDS_SETTLED]
        residual = float(max(errs)) if all(map(math.isfinite, errs)) else math.inf
        loss = float(sum(e * e for e in errs)) if math.isfinite(residual) else math.inf
        success = all(reached.values())
    else:
        tc, yc = target.curve
        yi = np.interp(tc, t, y)
        residual = float(np.sqrt(np.mean((yi - yc) ** 2)) / max(np.max(np.abs(yc)), 1e-9))
        loss = residual * residual
        success = residual <= target.curve_tolerance
    return FitResult(
        target=target,
        params=params,
        metrics=m,
        wanted=dict(target.metrics),
        reached=reached,
        residual=residual,
        success=bool(success),
        result=result,
        message=_message(target, params, m, reached, residual, success, settled),
        start=dict(start),
        curve=(t, y),
        loss=loss,
        solver=dict(solver),
        settled=settled,
        stuck=_stuck(target, params),
        warnings=target.warnings,
    )


def save_result(result: FitResult, path) -> Path:
    """Write ``result`` as JSON atomically; a failed fit never overwrites a previous result.

    A successful fit is written to ``path``; a failed one to ``<path stem>.failed.json``
    beside it (``path`` itself is left as it was).

    Returns:
        The path written.
    """
    path = Path(path)
    if not result.success:
        path = path.with_name(path.stem + ".failed.json")
    return write_json(path, result.to_json())
