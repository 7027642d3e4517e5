"""Cameras for `jaxwater.render`: the paper's three-quarter view of the pool, a top view,
and a close-up that follows a body.

Rendering module (numpy only). A `Camera` is a plain frozen dataclass; `Camera.resolve`
turns "three_quarter" / "top" into a camera fitted to a pool's bounds and an image aspect,
and "close_up" (or a `CloseUp`) into one framing a body of the frame and its dent, low and
from the side. Matrices are row-major numpy; the renderer transposes them for OpenGL.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np

from ._bodies import check_bodies, extents
from ._style import three_numbers

__all__ = ["CAMERAS", "FOLLOW_CAMERAS", "Camera", "CloseUp"]

CAMERAS = ("three_quarter", "top")  # fitted to the pool alone
FOLLOW_CAMERAS = ("close_up",)  # fitted to a body of the frame: `CloseUp`
_NAMES = CAMERAS + FOLLOW_CAMERAS


@dataclasses.dataclass(frozen=True)
class Camera:
    """A look-at camera, perspective (``fov_y`` degrees) or orthographic (``ortho_height``).

    Attributes:
        eye, target: (3,) world positions (world units); y is up.
        up: (3,) up direction (not parallel to target - eye).
        fov_y: vertical field of view in degrees, in (1, 170), for a perspective camera.
        ortho_height: visible height in world units for an orthographic camera (None: perspective).
        near, far: clip distances, 0 < near < far (world units).
    """

    eye: tuple[float, float, float]
    target: tuple[float, float, float] = (0.0, 0.0, 0.0)
    up: tuple[float, float, float] = (0.0, 1.0, 0.0)
    fov_y: float = 40.0
    ortho_height: float | None = None
    near: float = 0.5
    far: float = 200.0

    def __post_init__(self):
        object.__setattr__(self, "eye", three_numbers("Camera.eye", self.eye, " (world units)"))
        object.__setattr__(
            self, "target", three_numbers("Camera.target", self.target, " (world units)")
        )
        object.__setattr__(self, "up", three_numbers("Camera.up", self.up, " (world units)"))
        f = np.subtract(self.target, self.eye)
        if np.linalg.norm(f) < 1e-9:
            raise ValueError("Camera.eye and Camera.target must differ")
        if np.linalg.norm(np.cross(f, self.up)) < 1e-9 * np.linalg.norm(f):
            raise ValueError("Camera.up must not be parallel to target - eye")
        if not (math.isfinite(self.fov_y) and 1.0 < self.fov_y < 170.0):
            raise ValueError(f"Camera.fov_y must be in (1, 170) degrees; got {self.fov_y}")
        if self.ortho_height is not None and not (
            math.isfinite(self.ortho_height) and self.ortho_height > 0
        ):
            raise ValueError(f"Camera.ortho_height must be > 0 or None; got {self.ortho_height}")
        if not (math.isfinite(self.near) and math.isfinite(self.far) and 0 < self.near < self.far):
            raise ValueError(f"Camera needs 0 < near < far; got near={self.near}, far={self.far}")

    @property
    def ortho(self) -> bool:
        return self.ortho_height is not None

    @property
    def forward(self) -> np.ndarray:
        f = np.subtract(self.target, self.eye)
        return f / np.linalg.norm(f)

    def view_matrix(self) -> np.ndarray:
        """(4, 4) world -> eye (looking down -z), row-major."""
        f = self.forward
        s = np.cross(f, self.up)
        s /= np.linalg.norm(s)
        u = np.cross(s, f)
        m = np.eye(4)
        m[0, :3], m[1, :3], m[2, :3] = s, u, -f
        m[:3, 3] = -m[:3, :3] @ np.asarray(self.eye)
        return m

    def projection_matrix(self, aspect: float) -> np.ndarray:
        """(4, 4) eye -> clip for an image of width / height = ``aspect``, row-major."""
        n, f = self.near, self.far
        m = np.zeros((4, 4))
        if self.ortho:
            h = 0.5 * self.ortho_height
            w = h * aspect
            m[0, 0], m[1, 1] = 1 / w, 1 / h
            m[2, 2], m[2, 3] = -2 / (f - n), -(f + n) / (f - n)
            m[3, 3] = 1.0
        else:
            t = 1.0 / math.tan(math.radians(self.fov_y) / 2)
            m[0, 0], m[1, 1] = t / aspect, t
            m[2, 2], m[2, 3] = -(f + n) / (f - n), -2 * f * n / (f - n)
            m[3, 2] = -1.0
        return m

    @classmethod
    def three_quarter(cls, bounds, aspect: float = 16 / 9) -> Camera:
        """The paper's view: from beside a corner of the pool, above it, looking down at ~35°.

        Args:
            bounds: (x_min, x_max, z_min, z_max) of the pool (world units).
            aspect: image width / height; the distance grows so the pool fits.
        """
        x0, x1, z0, z1 = (float(b) for b in bounds)
        c = np.array([(x0 + x1) / 2, -0.5, (z0 + z1) / 2])
        d = np.array([-0.32, 0.52, -0.79])  # towards the eye: left, up, front (~30 deg down)
        d /= np.linalg.norm(d)
        corners = np.array([[x, y, z] for x in (x0, x1) for y in (-0.6, 0.6) for z in (z0, z1)])
        size = max(x1 - x0, z1 - z0)

        def ndc(cam):
            clip = (
                np.c_[corners, np.ones(8)] @ (cam.projection_matrix(aspect) @ cam.view_matrix()).T
            )
            return clip[:, :2] / clip[:, 3:4], clip[:, 3]

        def fitted(target):
            def fits(dist):
                cam = cls(
                    eye=tuple(target + dist * d),
                    target=tuple(target),
                    fov_y=40.0,
                    near=0.1,
                    far=1e4,
                )
                xy, w = ndc(cam)
                return bool(np.all(w > 0) and np.abs(xy).max() <= 0.9)

            lo, hi = 0.1 * size, 20.0 * size  # bisection on the distance: the pool just fits
            for _ in range(40):
                mid = 0.5 * (lo + hi)
                lo, hi = (lo, mid) if fits(mid) else (mid, hi)
            return hi

        # perspective squeezes the far half of the pool: move the target until the pool's
        # picture is centred, refitting the distance each time
        target = c.copy()
        for _ in range(6):
            dist = fitted(target)
            cam = cls(
                eye=tuple(target + dist * d), target=tuple(target), fov_y=40.0, near=0.1, far=1e4
            )
            xy, _ = ndc(cam)
            mid = 0.5 * (xy.min(0) + xy.max(0))
            v = cam.view_matrix()
            half_h = dist * math.tan(math.radians(20.0))
            target = target + v[0, :3] * mid[0] * half_h * aspect + v[1, :3] * mid[1] * half_h
        dist = fitted(target)
        return cls(
            eye=tuple(target + dist * d),
            target=tuple(target),
            fov_y=40.0,
            near=0.02 * dist,
            far=10 * dist,
        )

    @classmethod
    def top(cls, bounds, aspect: float = 16 / 9) -> Camera:
        """Straight down, orthographic, the whole pool in view (x to the right, z down the image).

        Args:
            bounds: (x_min, x_max, z_min, z_max) of the pool (world units).
            aspect: image width / height.
        """
        x0, x1, z0, z1 = (float(b) for b in bounds)
        cx, cz = (x0 + x1) / 2, (z0 + z1) / 2
        height = 1.08 * max(z1 - z0, (x1 - x0) / aspect)
        return cls(
            eye=(cx, 40.0, cz),
            target=(cx, 0.0, cz),
            up=(0.0, 0.0, -1.0),
            ortho_height=height,
            near=1.0,
            far=80.0,
        )

    @classmethod
    def resolve(cls, camera, bounds, aspect: float, bodies=None) -> Camera:
        """A `Camera` from a Camera, a `CloseUp` or a preset name ("three_quarter", "top",
        or "close_up", which is ``CloseUp()``: it needs the frame's ``bodies``)."""
        if isinstance(camera, Camera):
            return camera
        if isinstance(camera, CloseUp):
            return camera.camera(bodies, aspect)
        if isinstance(camera, str):
            if camera in CAMERAS:
                return _preset(camera, tuple(float(b) for b in bounds), float(aspect))
            if camera == "close_up":
                return CloseUp().camera(bodies, aspect)
            raise ValueError(
                f"camera must be one of {_NAMES}, a CloseUp or a Camera; got {camera!r}"
            )
        raise TypeError(
            f"camera must be one of {_NAMES}, a CloseUp or a Camera; got {type(camera).__name__}"
        )


@dataclasses.dataclass(frozen=True)
class CloseUp:
    """The close-up preset ("close_up"): a body and its dent, low and from the side.

    The camera follows the body across the water: it looks at the point of the rest water
    level (y = 0) under the body's centre, so frames whose body rests at the same (x, z)
    share one camera whatever the water does (a softer spring's deeper dent included).
    Its distance makes the body plus ``margin`` on either side fill the image's width.

    Attributes:
        body: index into the frame's body arrays (None: the last active body; the paper's
            pool lists the player first, so that is the pink body of ``paper_pool``).
        elevation: degrees above the water the camera looks down from, in (0, 90).
        azimuth: degrees from the pool's open side (-z, where the paper's camera stands)
            towards -x, in [-180, 180].
        margin: water shown beyond the body's horizontal radius on each side (world units,
            > 0); the dent of Eq. 1 spreads about 2-3 units around its push point.
        fov_y: vertical field of view in degrees, in (1, 120).
    """

    body: int | None = None
    elevation: float = 13.0
    azimuth: float = 20.0
    margin: float = 2.2
    fov_y: float = 35.0

    def __post_init__(self):
        if self.body is not None and (
            isinstance(self.body, bool) or not isinstance(self.body, int | np.integer)
        ):
            raise TypeError(f"CloseUp.body must be an int index or None; got {self.body!r}")
        for name, lo, hi in (
            ("elevation", 0.0, 90.0),
            ("azimuth", -180.0, 180.0),
            ("fov_y", 1.0, 120.0),
        ):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and lo <= v <= hi):
                raise ValueError(f"CloseUp.{name} must be in [{lo:g}, {hi:g}] degrees; got {v!r}")
        if self.elevation <= 0 or self.elevation >= 90 or self.fov_y <= 1:
            raise ValueError(
                f"CloseUp needs 0 < elevation < 90 and fov_y > 1 degrees; got "
                f"elevation={self.elevation}, fov_y={self.fov_y}"
            )
        if not (math.isfinite(self.margin) and self.margin > 0):
            raise ValueError(f"CloseUp.margin must be > 0 world units; got {self.margin!r}")

    def index(self, bodies) -> int:
        """The index of the body followed in these body arrays (`check_bodies`' format)."""
        bodies = check_bodies(bodies)
        if bodies is None or not len(bodies["kind"]):
            raise ValueError(
                "camera 'close_up' follows a body, and this frame has none: give the frame "
                "bodies (figures.frame(scene, state) does) or pass a Camera"
            )
        n = len(bodies["kind"])
        if self.body is None:
            active = np.flatnonzero(bodies["active"])
            if not len(active):
                raise ValueError("camera 'close_up': no body of this frame is active")
            return int(active[-1])
        if not -n <= self.body < n:
            raise ValueError(f"CloseUp.body is {self.body}, but the frame has {n} bodies")
        k = int(self.body) % n
        if not bodies["active"][k]:
            raise ValueError(f"CloseUp.body {self.body} is not active in this frame")
        return k

    def camera(self, bodies, aspect: float) -> Camera:
        """The `Camera` framing the followed body of ``bodies`` (the body arrays) in an
        image of width / height = ``aspect``."""
        b = check_bodies(bodies)
        k = self.index(b)
        _, horiz = extents(b)
        x, _, z = (float(c) for c in b["position"][k])
        target = np.array([x, 0.0, z])
        el, az = math.radians(self.elevation), math.radians(self.azimuth)
        towards_eye = np.array(
            [-math.sin(az) * math.cos(el), math.sin(el), -math.cos(az) * math.cos(el)]
        )
        half_w = float(horiz[k]) + self.margin
        tan_x = math.tan(math.radians(self.fov_y) / 2) * float(aspect)
        dist = half_w / tan_x
        return Camera(
            eye=tuple(target + dist * towards_eye),
            target=tuple(target),
            fov_y=self.fov_y,
            near=0.05 * dist,
            far=60.0 * dist,
        )


@functools.lru_cache(maxsize=64)
def _preset(name: str, bounds: tuple, aspect: float) -> Camera:
    # presets are fitted by a small search: do it once per pool and image shape
    return getattr(Camera, name)(bounds, aspect)
