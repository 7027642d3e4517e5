"""Fit the paper model, with its wave term, to a surface over time.

A fitting test of its own kind, beside the settling tests of `_settling.py`: the target is
the height of the surface at chosen vertices (or all of them) after every few steps, from
any source: the paper model itself with hidden parameters, or the shallow-water reference
(`jaxwater.reference_fluid`). The fit moves spring, damping, force_offset and wave_speed of
`jaxwater.WaterParams` (dt and the pushes stay fixed) by Levenberg-Marquardt on the height
residuals (optimistix), differentiating through `jaxwater.rollout`.

Each parameter is a smooth function of an unconstrained one, so that every trial is a stable
step: spring = exp(a), damping = sigmoid(b) / dt, force_offset = d, wave_speed =
sigmoid(e) * 0.65 spacing / dt (below the CFL limit 1/sqrt(2), with room for the spring).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from .._mesh import Mesh
from .._water import Pushes, WaterParams, WaterState, probe, rollout

__all__ = ["WaveFit", "fit_surface", "surface_heights"]

NAMES = ("spring", "damping", "force_offset", "wave_speed")
_COURANT_CAP = 0.65


def surface_heights(
    params: WaterParams,
    mesh: Mesh,
    pushes: Pushes,
    n_steps: int,
    every: int = 1,
    indices=None,
):
    """(n_steps // every, P) heights u_y of the vertices ``indices`` (all if None) after every
    ``every`` steps of `jaxwater.rollout` from rest: the quantity `fit_surface` matches."""
    idx = np.arange(mesh.n_vertices) if indices is None else np.asarray(indices)
    state = WaterState.rest(mesh)
    return rollout(params, mesh, state, pushes, n_steps, record=probe(idx), every=every)[1]


def _to_params(z, dt, spacing, walls):
    cmax = _COURANT_CAP * spacing / dt
    return WaterParams(
        spring=jnp.exp(z[0]),
        damping=jax.nn.sigmoid(z[1]) / dt,
        force_offset=z[2],
        dt=dt,
        wave_speed=jax.nn.sigmoid(z[3]) * cmax,
        walls=walls,
    )


def _from_params(p: dict, dt, spacing):
    def logit(q):
        q = min(max(q, 1e-9), 1 - 1e-9)
        return math.log(q / (1 - q))

    cmax = _COURANT_CAP * spacing / dt
    return np.array(
        [
            math.log(p["spring"]),
            logit(p["damping"] * dt),
            p["force_offset"],
            logit(p["wave_speed"] / cmax),
        ]
    )


@dataclass
class WaveFit:
    """The result of `fit_surface`.

    Attributes:
        params: fitted {"spring", "damping", "force_offset", "wave_speed"} (floats).
        start: the start, the same keys.
        heights: (n_out, P) fitted model's heights; target: the target (n_out, P).
        rms: root mean square height residual (world units); rms_target: of the target.
        steps: optimiser steps taken; result: optimistix's result message ("" on success).
    """

    params: dict
    start: dict
    heights: np.ndarray
    target: np.ndarray
    rms: float
    rms_target: float
    steps: int
    result: str

    @property
    def residual(self) -> np.ndarray:
        """(n_out, P) model minus target heights."""
        return self.heights - self.target

    def water_params(self, dt: float, walls: str = "reflecting") -> WaterParams:
        return WaterParams(dt=dt, walls=walls, **self.params)


def fit_surface(
    target,
    mesh: Mesh,
    pushes: Pushes,
    *,
    every: int = 1,
    indices=None,
    start: dict | None = None,
    dt: float = 0.02,
    walls: str = "reflecting",
    max_steps: int = 200,
    rtol: float = 1e-8,
    atol: float = 1e-10,
) -> WaveFit:
    """Fit spring, damping, force_offset and wave_speed so the model's heights match ``target``.

    Args:
        target: (n_out, P) heights after every ``every`` steps (P = len(indices), or all
            vertices when indices is None), as `surface_heights` returns them.
        mesh, pushes: the grid and the fixed pushes ((K, 3), or timed (T, K, 3) with T =
            n_out * every) that drive the model.
        start: starting parameters (all four keys); default spring 10, damping 1,
            force_offset 0.5, wave_speed 1.
        dt: the model's time step (seconds, fixed). walls: the wave term's walls.
        max_steps, rtol, atol: Levenberg-Marquardt's budget and tolerances (optimistix).

    Returns:
        A `WaveFit`.
    """
    target = np.asarray(target, dtype=float)
    if target.ndim != 2:
        raise ValueError(f"target must be (n_out, P) heights; got shape {target.shape}")
    n_steps = target.shape[0] * every
    start = dict(
        {"spring": 10.0, "damping": 1.0, "force_offset": 0.5, "wave_speed": 1.0}, **(start or {})
    )
    unknown = set(start) - set(NAMES)
    if unknown:
        raise ValueError(f"start has unknown parameters {sorted(unknown)}; allowed {NAMES}")
    cmax = _COURANT_CAP * mesh.spacing / dt
    if not 0 < start["wave_speed"] < cmax:
        raise ValueError(
            f"start wave_speed must be in (0, {cmax:.4g}) world units/s (Courant number "
            f"{_COURANT_CAP} on this mesh and dt); got {start['wave_speed']}"
        )
    y = jnp.asarray(target)
    scale = float(np.sqrt(np.mean(target**2))) or 1.0

    def residuals(z, _):
        p = _to_params(z, dt, mesh.spacing, walls)
        return (surface_heights(p, mesh, pushes, n_steps, every, indices) - y) / scale

    z0 = jnp.asarray(_from_params(start, dt, mesh.spacing), dtype=y.dtype)
    solver = optx.LevenbergMarquardt(rtol=rtol, atol=atol)
    sol = optx.least_squares(residuals, solver, z0, max_steps=max_steps, throw=False)
    p = _to_params(sol.value, dt, mesh.spacing, walls)
    fitted = {k: float(getattr(p, k)) for k in NAMES}
    heights = np.asarray(surface_heights(p, mesh, pushes, n_steps, every, indices))
    ok = sol.result == optx.RESULTS.successful
    return WaveFit(
        params=fitted,
        start=start,
        heights=heights,
        target=target,
        rms=float(np.sqrt(np.mean((heights - target) ** 2))),
        rms_target=scale,
        steps=int(sol.stats["num_steps"]),
        result="" if ok else optx.RESULTS[sol.result],
    )
