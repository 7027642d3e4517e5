"""A physical reference for the paper's water: linearised shallow water on the same grid.

For comparison only, not for play: plain NumPy, small and clear. The paper's rule
moves each vertex as an oscillator of its own; real shallow water lets a disturbance travel
at sqrt(g depth). Here the surface height eta lives on the mesh's vertices and the depth-
averaged velocity on the edges between them (a staggered grid), with the pool's floor at
``depth`` below the rest water and closed walls (no flow through the grid's edge):

    du/dt   = -g grad(eta + p) - damping u        (momentum; p: a body's pressure head)
    deta/dt = -depth div(u)                       (mass)

One step of length dt updates u from the old eta, then eta from the new u (forward-backward,
stable while sqrt(g depth) dt / spacing < 1/sqrt(2)). Eliminating u gives the damped wave
equation eta_tt = g depth L(eta + p) - damping eta_t with L the grid's 5-point Laplacian,
so (closed forms, checked in tests/test_reference_fluid.py):
- a ring runs outward at c = sqrt(g depth);
- the wall mode eta = cos(pi m (i + 1/2) / n) along one axis is an exact mode of the grid,
  L eta = -k2 eta with k2 = (4 / spacing^2) sin^2(pi m / (2 n)); in continuous time it rings
  at omega = sqrt(g depth k2 - damping^2 / 4) and decays as exp(-damping t / 2) (`mode`).

A floating body presses the water with the pressure of its submerged volume: rho g times the
height of its submerged column at each vertex, here as a head p (world units of water,
`sphere_head`); its integral over the surface is the submerged volume, so the total push is
the buoyancy rho g V. With a body held still the water settles to eta = -p + mean(p) (mass is
conserved in the closed pool).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["GRAVITY", "ShallowWater", "mode", "sphere_head", "wave_speed"]

GRAVITY = 9.81  # m/s^2, as the paper's Unity project (Physics.gravity)


def wave_speed(depth: float, g: float = GRAVITY) -> float:
    """sqrt(g depth), the speed of long waves on water ``depth`` deep (world units/s)."""
    return math.sqrt(g * depth)


def mode(n: int, m: int, spacing: float, depth: float, damping: float, g: float = GRAVITY):
    """(omega, decay rate) in continuous time of the wall mode m of a grid n vertices long:
    omega = sqrt(g depth k2 - damping^2 / 4), decay damping / 2 (per second)."""
    k2 = 4.0 / spacing**2 * math.sin(math.pi * m / (2 * n)) ** 2
    return math.sqrt(g * depth * k2 - 0.25 * damping**2), 0.5 * damping


def sphere_head(x, z, center, radius: float):
    """Submerged column height of a sphere under the rest water (y = 0) at points (x, z).

    The height, in world units, of the part of the vertical chord through (x, z) that lies
    below y = 0: the pressure head p = pressure / (rho g). Its integral over x and z is the
    sphere's submerged volume. Arrays x, z of any matching shape; center (3,).
    """
    cx, cy, cz = (float(v) for v in center)
    r2 = (np.asarray(x) - cx) ** 2 + (np.asarray(z) - cz) ** 2
    s = np.sqrt(np.maximum(radius**2 - r2, 0.0))
    bottom, top = cy - s, np.minimum(cy + s, 0.0)
    return np.where(r2 < radius**2, np.maximum(top - bottom, 0.0), 0.0)


@dataclass
class ShallowWater:
    """Linearised shallow water on an (nx, nz) vertex grid (see the module docstring).

    Attributes:
        shape: (nx, nz) vertices, vertex (ix, iz) at index ix * nz + iz as `jaxwater.Mesh`.
        spacing: vertex spacing (world units).
        depth: still-water depth to the floor (world units); the paper's pool is 3.7 deep.
        damping: linear friction on the velocity (per second), >= 0.
        dt: time step (seconds), with sqrt(g depth) dt / spacing < 1/sqrt(2).
        g: gravity (world units per second squared).
    """

    shape: tuple[int, int]
    spacing: float
    depth: float = 3.7
    damping: float = 0.0
    dt: float = 0.02
    g: float = GRAVITY

    def __post_init__(self):
        for name in ("spacing", "depth", "dt", "g"):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"ShallowWater.{name} must be finite and > 0; got {v}")
        if not (math.isfinite(self.damping) and 0 <= self.damping * self.dt < 1):
            raise ValueError(
                f"ShallowWater.damping must be >= 0 with damping * dt < 1; got {self.damping}"
            )
        courant = self.c * self.dt / self.spacing
        if courant >= 1 / math.sqrt(2):
            raise ValueError(
                f"sqrt(g depth) dt / spacing must be < 1/sqrt(2) (CFL); got {courant:.4g}. "
                f"The largest stable dt is {self.spacing / (math.sqrt(2) * self.c):.6g} s "
                "(exclusive)."
            )

    @property
    def c(self) -> float:
        """Wave speed sqrt(g depth) (world units per second)."""
        return wave_speed(self.depth, self.g)

    def rest(self):
        """(eta (nx, nz), u (nx - 1, nz), w (nx, nz - 1)) all zero: still water."""
        nx, nz = self.shape
        return np.zeros((nx, nz)), np.zeros((nx - 1, nz)), np.zeros((nx, nz - 1))

    def step(self, eta, u, w, head=None):
        """One forward-backward step; head: (nx, nz) pressure head p, or None. Returns new
        (eta, u, w); u, w are the velocities on the x and z edges (closed walls)."""
        h, dt, g = self.spacing, self.dt, self.g
        level = eta if head is None else eta + head
        keep = 1.0 - self.damping * dt
        u = u * keep - dt * g * np.diff(level, axis=0) / h
        w = w * keep - dt * g * np.diff(level, axis=1) / h
        flux_x = np.pad(u, ((1, 1), (0, 0)))  # zero flux through the walls
        flux_z = np.pad(w, ((0, 0), (1, 1)))
        div = (np.diff(flux_x, axis=0) + np.diff(flux_z, axis=1)) / h
        return eta - dt * self.depth * div, u, w

    def run(self, n_steps: int, eta0=None, head=None, every: int = 1):
        """Heights after every ``every`` steps: (n_steps // every, nx * nz), flat like a
        mesh's vertices. eta0: (nx, nz) start (still water if None); head: (nx, nz) fixed
        pressure head, or a function of the step index returning one."""
        eta, u, w = self.rest()
        if eta0 is not None:
            eta = np.array(eta0, dtype=float).reshape(self.shape)
        out = []
        for i in range(n_steps):
            p = head(i) if callable(head) else head
            eta, u, w = self.step(eta, u, w, p)
            if (i + 1) % every == 0:
                out.append(eta.reshape(-1).copy())
        return np.array(out)
