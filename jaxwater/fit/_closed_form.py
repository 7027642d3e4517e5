"""Closed-form start for a fit: the discrete update's poles, not the continuous oscillator's.

Part of `jaxwater.fit`. One vertex under the water step (`jaxwater.step`) is the linear map
    v' = (v - u k dt) D,  u' = u + v' dt,   D = 1 - c dt   (k = spring, c = damping)
whose matrix has trace 1 + D - k dt^2 D and determinant D. Its poles r e^(+-i theta) give a
decay rate sigma = -ln(r) / dt and a damped frequency wd = theta / dt; metric formulas in
(sigma, wd) are then within about 0.1 point of the sampled overshoot, where the continuous
formulas in (sqrt(k), c / (2 sqrt(k))) miss by several points (a 10 % spec gave 7.2 %).
Inverting: a = exp(-2 zeta wn dt), damping = (1 - a) / dt,
spring = (1 + a - 2 exp(-zeta wn dt) cos(wd dt)) / (a dt^2).

Under a fixed push point Eq. 1 stiffens the vertex (the force falls as it moves away), so the
landing test uses k_eff = k + 2 F (o + u) / (1 + (o + u)^2)^2 at the resting sag u.

Under a re-cast push (the default, and the pool) the vertex stays at distance o from the
offset point, so the linear sag F / (k (1 + o^2)) holds while the face under the push stays
flat. Deeper the hit face tilts by theta and the sag is F cos(theta) / (k (1 + o^2)), with a
theta that grows fast with the dent (measured, m = 2 on the paper pool: the rollout's sag is
0.99 of the linear one at F / k = 0.5, 0.96 at 1, 0.58 at 2, 0.35 at 4). No simple law
fits that, so the start keeps the linear form and overestimates the sag of deep looks; the
rollout-based Levenberg-Marquardt and, where it ends short, the restarts from a scan of the
box do the rest (the stormy look needs them).
A pool test is a landing under a re-cast push; a capsule of scale >= 2 casts two more rays
at +-(scale - 1) along x, each adding F / (1 + o^2 + (scale - 1)^2) at the centre vertex.
"""

from __future__ import annotations

import math

import numpy as np

from ._settling import SettlingTest

__all__ = ["closed_form_metrics", "closed_form_start", "discrete_from_poles", "poles"]

BAND = 0.02


def discrete_from_poles(zeta: float, wn: float, dt: float) -> tuple[float, float]:
    """(spring, damping) whose discrete update has the poles of (zeta, wn) sampled at dt.

    Args:
        zeta: damping ratio (< 1: the poles are exp((-zeta wn +- i wd) dt)).
        wn: natural angular frequency (rad/s).
        dt: time step (seconds).
    """
    sigma = zeta * wn
    wd = wn * math.sqrt(max(1.0 - zeta * zeta, 0.0))
    a = math.exp(-2.0 * sigma * dt)
    damping = (1.0 - a) / dt
    spring = (1.0 + a - 2.0 * math.exp(-sigma * dt) * math.cos(wd * dt)) / (a * dt * dt)
    return spring, damping


def poles(spring: float, damping: float, dt: float) -> tuple[float, float]:
    """(sigma, wd) of the discrete update: decay rate (1/s) and damped frequency (rad/s).

    wd = 0 when the poles are real (overdamped); sigma is then the slower pole's rate.
    """
    d = 1.0 - damping * dt
    tr = 1.0 + d - spring * dt * dt * d
    disc = tr * tr - 4.0 * d
    if d <= 0:
        return math.inf, 0.0
    if disc < 0:
        r = math.sqrt(d)
        theta = math.acos(max(-1.0, min(1.0, tr / (2.0 * r))))
        return -math.log(r) / dt, theta / dt
    lam = (abs(tr) + math.sqrt(disc)) / 2.0
    return (-math.log(lam) / dt if lam > 0 else math.inf), 0.0


def _side_rays(test: SettlingTest) -> float:
    """Extra pull at the centre vertex from a pool capsule's side rays, per unit F / k."""
    if test.kind != "pool" or test.shape != "capsule" or test.radius / 0.5 < 2.0:
        return 0.0
    return (test.radius / 0.5 - 1.0) ** 2


def _resting_sag(force: float, spring: float, offset: float, push: str, side=0.0) -> float:
    if push == "recast":
        extra = 2.0 / (1.0 + offset * offset + side) if side else 0.0
        return force * (1.0 / (1.0 + offset * offset) + extra) / spring
    u = force / (spring * (1.0 + offset * offset))
    for _ in range(60):  # Newton on spring u - F / (1 + (o + u)^2)
        d = offset + u
        g = spring * u - force / (1.0 + d * d)
        dg = spring + 2.0 * force * d / (1.0 + d * d) ** 2
        u = max(u - g / dg, 1e-9)
    return u


def closed_form_metrics(test: SettlingTest, p: dict[str, float]) -> dict[str, float]:
    """Predicted sag, peak, overshoot, settling_time, period of ``test`` for parameters ``p``.

    From the poles of the (linearised) discrete update; a fast guide for the start, not a
    replacement for the rollout.
    """
    k, c, o, dt = p["spring"], p["damping"], p["force_offset"], p["dt"]
    f = test.force
    sag = _resting_sag(f, k, o, test.push, _side_rays(test)) if test.kind != "impact" else 0.0
    k_eff = k
    if test.kind == "landing" and test.push == "fixed":
        d = o + sag
        k_eff = k + 2.0 * f * d / (1.0 + d * d) ** 2
    sigma, wd = poles(k_eff, c, dt)
    if wd > 0:
        zeta = sigma / math.hypot(sigma, wd)
        over = math.exp(-math.pi * sigma / wd)
        settle = math.log(1.0 / (BAND * math.sqrt(max(1.0 - zeta * zeta, 1e-12)))) / sigma
        per = 2.0 * math.pi / wd
    else:
        over, per = 0.0, math.nan
        settle = math.log(1.0 / BAND) / sigma if sigma > 0 else math.inf
    if test.kind in ("landing", "pool"):
        peak = sag * (1.0 + over)
    elif test.kind == "release":
        peak = sag
    else:  # impact: velocity J / (1 + o^2) (Eq. 1 at distance o), then the free response
        v0 = test.mass * test.speed / (1.0 + o * o)
        if wd > 0:
            ts = math.atan2(wd, sigma) / wd
            peak = v0 / wd * math.exp(-sigma * ts) * math.sin(wd * ts)
        else:
            peak = v0 / math.e / max(sigma, 1e-9)
    return {"sag": sag, "peak": peak, "overshoot": over, "settling_time": settle, "period": per}


def closed_form_start(
    test: SettlingTest,
    wanted: dict[str, float],
    free: dict[str, tuple[float, float]],
    fixed: dict[str, float],
    tolerances: dict[str, float],
) -> dict[str, float]:
    """Free parameters whose closed-form metrics best match ``wanted``, inside the box.

    A bounded least-squares fit (`_bounded_lm`, milliseconds) of `closed_form_metrics` in
    log parameters from a few interior points; the best is returned, kept 2 % of the log box
    away from its faces so that the bounded transform has a gradient there.
    """
    names = [k for k in ("spring", "damping", "force_offset", "dt") if k in free]
    lo = np.log([free[k][0] for k in names])
    hi = np.log([free[k][1] for k in names])
    keys = list(wanted)

    def resid(x):
        p = dict(fixed)
        p.update({k: float(np.exp(v)) for k, v in zip(names, x)})
        try:
            m = closed_form_metrics(test, p)
        except (ValueError, OverflowError, ZeroDivisionError):
            return np.full(len(keys), 1e3)
        r = [(m[k] - wanted[k]) / tolerances[k] for k in keys]
        return np.nan_to_num(np.asarray(r, float), nan=1e3, posinf=1e3, neginf=-1e3)

    best, best_cost = None, math.inf
    for frac in (0.5, 0.25, 0.75, 0.1, 0.9):
        for flip in (False, True):
            f = np.full(len(names), frac)
            if flip and len(names) > 1:
                f[1::2] = 1.0 - frac
            x0 = lo + f * (hi - lo)
            x, cost = _bounded_lm(resid, x0, lo, hi)
            if cost < best_cost:
                best, best_cost = x, cost
    margin = 0.02 * (hi - lo)
    x = np.clip(best, lo + margin, hi - margin)
    return {k: float(np.exp(v)) for k, v in zip(names, x)}


def _bounded_lm(resid, x0, lo, hi, max_iter: int = 100) -> tuple[np.ndarray, float]:
    """Projected Levenberg-Marquardt for a small bounded least-squares problem (NumPy).

    Minimises 0.5 |resid(x)|^2 over lo <= x <= hi from x0, with a forward-difference
    Jacobian (steps into the box) and Marquardt's diagonal scaling; steps are clipped to the
    box. For the closed-form start (2-4 unknowns, each residual a few microseconds); it keeps
    scipy.optimize (about a second to import) out of a fit's start-up.

    Returns:
        (x, cost) at the best point found.
    """
    x = np.clip(np.asarray(x0, float), lo, hi)
    span = np.maximum(hi - lo, 1e-12)
    r = resid(x)
    cost = 0.5 * float(r @ r)
    lam = 1e-3
    for _ in range(max_iter):
        h = 1e-7 * span
        step = np.where(x + h <= hi, h, -h)
        jac = np.empty((r.size, x.size))
        for i in range(x.size):
            xi = x.copy()
            xi[i] += step[i]
            jac[:, i] = (resid(xi) - r) / step[i]
        a = jac.T @ jac
        g = jac.T @ r
        d = np.maximum(np.diag(a), 1e-12 * float(np.max(np.diag(a), initial=1.0)))
        while True:
            try:
                dx = np.linalg.solve(a + lam * np.diag(d), -g)
            except np.linalg.LinAlgError:
                dx = np.zeros_like(x)
            xn = np.clip(x + dx, lo, hi)
            rn = resid(xn)
            cn = 0.5 * float(rn @ rn)
            if cn < cost:
                break
            lam *= 4.0
            if lam > 1e12:
                return x, cost
        moved = float(np.max(np.abs(xn - x) / span))
        gain = cost - cn
        x, r, cost = xn, rn, cn
        lam = max(lam / 3.0, 1e-12)
        if moved < 1e-10 or gain <= 1e-14 * max(cost, 1e-300):
            break
    return x, cost
