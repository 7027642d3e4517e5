"""Ripples: a seeded, deterministic ring-particle system per body (the paper's ripple layer),
or the layer made from the simulated heights (`HeightRipples`, for water with a wave term).

Rendering module (numpy only). In the paper's Unity project each body carries a particle
system that follows it; a top-down camera renders the particles into a texture the water
shader samples and blends as foam. Here a body in contact with the water emits a ring every
``spacing`` world units it travels, a few rings when it lands, and a slow trickle while it
bobs in place; each ring expands and fades over its lifetime. The same inputs in the same
order give the same rings (one ``numpy.random.Generator`` seeded once).
"""

from __future__ import annotations

import math

import numpy as np

from ._bodies import check_bodies, extents

__all__ = ["HeightRipples", "Ripples"]


class Ripples:
    """Ring particles spawned by moving and landing bodies.

    Args:
        seed: seed of the jitter (ring position, size, lifetime).
        spacing: world units a body travels between two rings (> 0).
        lifetime: seconds a ring lives (> 0).
        growth: world units a ring's radius grows over its life, beyond the body's radius.
        width: half width of a ring, world units (> 0).
        landing_rings: rings spawned when a body lands on the water.
        idle_rate: rings per second from a body resting in the water (0 = none).
        contact_margin: a body counts as in the water when its bottom is below the surface
            plus this margin and its top above the surface (world units).
        max_particles: the oldest rings are dropped beyond this many.
    """

    def __init__(
        self,
        seed: int = 0,
        spacing: float = 1.0,
        lifetime: float = 1.3,
        growth: float = 1.4,
        width: float = 0.08,
        landing_rings: int = 2,
        idle_rate: float = 0.4,
        contact_margin: float = 0.2,
        max_particles: int = 512,
    ):
        for name, v in (("spacing", spacing), ("lifetime", lifetime), ("width", width)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"Ripples.{name} must be finite and > 0; got {v!r}")
        if not (math.isfinite(idle_rate) and idle_rate >= 0):
            raise ValueError(f"Ripples.idle_rate must be >= 0 (rings per second); got {idle_rate}")
        if int(max_particles) < 1 or int(landing_rings) < 0:
            raise ValueError("Ripples.max_particles must be >= 1 and landing_rings >= 0")
        self.seed = int(seed)
        self.spacing, self.lifetime, self.growth, self.width = spacing, lifetime, growth, width
        self.landing_rings, self.idle_rate = int(landing_rings), idle_rate
        self.contact_margin, self.max_particles = contact_margin, int(max_particles)
        self.reset()

    def reset(self) -> None:
        """Forget all rings and body history; the jitter sequence starts again from ``seed``."""
        self._rng = np.random.default_rng(self.seed)
        self._t = None
        self._last_pos = None
        self._contact = None
        self._travel = None
        self._idle = None
        # particle columns: birth time, x, z, start radius, end radius, lifetime
        self._p = np.zeros((0, 6))

    @property
    def time(self) -> float | None:
        """Time of the last update (seconds), None before the first."""
        return self._t

    def __len__(self) -> int:
        return len(self._p)

    def _spawn(self, t, x, z, r0, strength, count=1, stagger=0.0):
        rng = self._rng
        for k in range(count):
            jitter = rng.normal(0.0, 0.05, 2) * r0
            life = self.lifetime * rng.uniform(0.85, 1.15)
            grow = self.growth * strength * rng.uniform(0.8, 1.2)
            row = [t + k * stagger, x + jitter[0], z + jitter[1], r0 * 0.9, r0 + grow, life]
            self._p = np.vstack([self._p, row])
        if len(self._p) > self.max_particles:
            self._p = self._p[-self.max_particles :]

    def update(self, t: float, bodies, surface=None) -> None:
        """Advance to time ``t`` (seconds) with the bodies' state at that time.

        Args:
            t: time; calls with the same t are ignored, an earlier t resets the system.
            bodies: the renderer's body dict (position (N, 3), optional velocity (N, 3), ...).
            surface: (N,) water height under each body (world units); default 0 (rest level).
        """
        t = float(t)
        if not math.isfinite(t):
            raise ValueError(f"Ripples.update: t must be finite (seconds); got {t}")
        if self._t is not None and t == self._t:
            return
        if self._t is not None and t < self._t:
            self.reset()
        b = check_bodies(bodies)
        if b is None or len(b["kind"]) == 0:
            self._t = t
            self._expire(t)
            return
        n = len(b["kind"])
        pos = b["position"].astype(np.float64)
        surf = np.zeros(n) if surface is None else np.broadcast_to(np.asarray(surface, float), (n,))
        vert, horiz = extents(b)
        contact = (
            (pos[:, 1] - vert <= surf + self.contact_margin)
            & (pos[:, 1] + vert >= surf)
            & b["active"]
        )
        if self._last_pos is None or len(self._last_pos) != n:
            # first sight of these bodies: no history, so no landing and no travel yet
            self._last_pos, self._contact = pos.copy(), contact.copy()
            self._travel, self._idle = np.zeros(n), self._rng.uniform(0, 1, n)
            self._t = t
            return
        dt = t - self._t
        vel = b.get("velocity")
        vy = vel[:, 1] if vel is not None else (pos[:, 1] - self._last_pos[:, 1]) / dt
        for i in range(n):
            if not contact[i]:
                continue
            x, z, r0 = pos[i, 0], pos[i, 2], float(horiz[i])
            if not self._contact[i]:
                # landing: a burst whose size grows with the impact speed
                strength = float(np.clip(abs(vy[i]) / 4.0, 0.6, 2.0))
                self._spawn(t, x, z, r0, strength, self.landing_rings, stagger=0.12)
            step = float(np.hypot(*(pos[i, [0, 2]] - self._last_pos[i, [0, 2]])))
            self._travel[i] += step
            # emit along the path travelled since the last update, one ring per `spacing`
            while self._travel[i] >= self.spacing:
                self._travel[i] -= self.spacing
                back = self._travel[i] / max(step, 1e-9)
                px, pz = pos[i, [0, 2]] - back * (pos[i, [0, 2]] - self._last_pos[i, [0, 2]])
                self._spawn(t, px, pz, r0, 1.0)
            self._idle[i] += self.idle_rate * dt
            while self._idle[i] >= 1.0:
                self._idle[i] -= 1.0
                self._spawn(t, x, z, r0, 0.6)
        self._last_pos, self._contact, self._t = pos.copy(), contact.copy(), t
        self._expire(t)

    def _expire(self, t: float) -> None:
        if len(self._p):
            self._p = self._p[t - self._p[:, 0] < self._p[:, 5]]

    def particles(self, t: float | None = None) -> dict[str, np.ndarray]:
        """The live rings at time t (default: the last update): centre (P, 2) world (x, z),
        radius (P,), width (P,), intensity (P,) in [0, 1]; all float32."""
        t = self._t if t is None else float(t)
        p = self._p
        if t is None or len(p) == 0:
            z = np.zeros(0, np.float32)
            return {"center": np.zeros((0, 2), np.float32), "radius": z, "width": z, "intensity": z}
        age = (t - p[:, 0]) / p[:, 5]
        live = (age >= 0) & (age < 1)
        p, a = p[live], age[live]
        ease = 1 - (1 - a) ** 2  # fast at first, then slowing, like a real ring wave
        return {
            "center": p[:, 1:3].astype(np.float32),
            "radius": (p[:, 3] + (p[:, 4] - p[:, 3]) * ease).astype(np.float32),
            "width": (self.width * (1 + 1.5 * a)).astype(np.float32),
            "intensity": (0.95 * (1 - a) ** 1.5 * np.minimum(1.0, a * 12)).astype(np.float32),
        }


class HeightRipples:
    """The ripple layer from the simulated water instead of particles.

    With a wave term (``WaterParams.wave_speed`` > 0) the heights themselves carry rings that
    travel, so the layer can show them: its intensity at each texel is the surface's slope
    |grad u_y| there (bilinear in the grid's cells), over ``slope`` and clipped to [0, 1].
    Pass one as a `Frame`'s ``ripples``; it keeps no state.

    Args:
        slope: the slope (height per world unit) drawn at full intensity, > 0.
    """

    def __init__(self, slope: float = 0.05):
        if not (math.isfinite(slope) and slope > 0):
            raise ValueError(f"HeightRipples.slope must be finite and > 0; got {slope!r}")
        self.slope = float(slope)

    def layer(self, mesh, vertices, rect, size) -> np.ndarray:
        """The layer, (rows along z, columns along x) float32 in [0, 1], ``size`` = (columns,
        rows) texels over ``rect`` = (x0, z0, size_x, size_z): the texture's layout.

        Args:
            mesh: the `jaxwater.Mesh` of the vertices; vertices: (V, 3) world positions.
        """
        nx, nz = mesh.shape
        h = np.asarray(vertices, np.float64)[:, 1].reshape(nx, nz)
        gx, gz = np.gradient(h, mesh.spacing) if min(nx, nz) > 1 else (0 * h, 0 * h)
        mag = np.hypot(gx, gz)
        cols, rows = size
        x0, z0, sx, sz = rect
        x = x0 + (np.arange(cols) + 0.5) * sx / cols
        z = z0 + (np.arange(rows) + 0.5) * sz / rows
        fx = (x - mesh.origin[0]) / mesh.spacing
        fz = (z - mesh.origin[1]) / mesh.spacing
        inside = ((fx >= 0) & (fx <= nx - 1))[None, :] & ((fz >= 0) & (fz <= nz - 1))[:, None]
        ix = np.clip(np.floor(fx).astype(int), 0, max(nx - 2, 0))
        iz = np.clip(np.floor(fz).astype(int), 0, max(nz - 2, 0))
        ax = np.clip(fx - ix, 0, 1)[None, :]
        az = np.clip(fz - iz, 0, 1)[:, None]
        jx, jz = np.minimum(ix + 1, nx - 1), np.minimum(iz + 1, nz - 1)
        m = mag.T  # (nz, nx): rows along z
        v = (
            m[iz][:, ix] * (1 - ax) * (1 - az)
            + m[iz][:, jx] * ax * (1 - az)
            + m[jz][:, ix] * (1 - ax) * az
            + m[jz][:, jx] * ax * az
        )
        return np.where(inside, np.clip(v / self.slope, 0.0, 1.0), 0.0).astype(np.float32)
