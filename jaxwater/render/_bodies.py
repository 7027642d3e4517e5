"""Checking and measuring the body arrays the renderer draws (`jaxwater.scene.body_arrays`).

Rendering module (numpy only). The dict format, N bodies:
    kind (N,) int (0 sphere, 1 capsule, 2 box), position (N, 3), quaternion (N, 4) wxyz,
    size (N, 3) (sphere: size[0] = radius; capsule: radius, half-length along local x; box:
    half extents), color (N, 3) in [0, 1], optional active (N,) bool, optional velocity (N, 3).
"""

from __future__ import annotations

import numpy as np

from .._kinds import BOX, CAPSULE, SPHERE

__all__ = ["check_bodies", "extents", "rotation_matrices"]

_FIELDS = {"kind": (), "position": (3,), "quaternion": (4,), "size": (3,), "color": (3,)}


def check_bodies(bodies) -> dict[str, np.ndarray] | None:
    """Validate a body dict; returns float32/int32/bool numpy arrays (None for no bodies)."""
    if bodies is None:
        return None
    if not isinstance(bodies, dict):
        raise TypeError(f"bodies must be a dict of arrays or None; got {type(bodies).__name__}")
    missing = [k for k in _FIELDS if k not in bodies]
    if missing:
        raise ValueError(f"bodies is missing {missing}; it needs {list(_FIELDS)}")
    kind = np.asarray(bodies["kind"])
    if kind.ndim != 1:
        raise ValueError(f"bodies['kind'] must have shape (N,); got {kind.shape}")
    n = kind.shape[0]
    if not np.all(np.isin(kind, (SPHERE, CAPSULE, BOX))):
        raise ValueError(f"bodies['kind'] must be 0 (sphere), 1 (capsule) or 2 (box); got {kind}")
    out = {"kind": kind.astype(np.int32)}
    for name, tail in _FIELDS.items():
        if name == "kind":
            continue
        a = np.asarray(bodies[name], dtype=np.float32)
        if a.shape != (n, *tail):
            raise ValueError(f"bodies[{name!r}] must have shape {(n, *tail)}; got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"bodies[{name!r}] must be finite; got {a.tolist()}")
        out[name] = a
    if np.any(out["size"][:, 0] <= 0):
        raise ValueError(
            f"bodies['size'][:, 0] (radius / half extent) must be > 0; got {out['size']}"
        )
    qn = np.linalg.norm(out["quaternion"], axis=1)
    if np.any(qn < 1e-6):
        raise ValueError("bodies['quaternion'] must be non-zero (w, x, y, z)")
    out["quaternion"] = out["quaternion"] / qn[:, None]
    act = bodies.get("active")
    out["active"] = np.ones(n, bool) if act is None else np.asarray(act, bool).reshape(n)
    vel = bodies.get("velocity")
    if vel is not None:
        vel = np.asarray(vel, np.float32)
        if vel.shape != (n, 3) or not np.all(np.isfinite(vel)):
            raise ValueError(f"bodies['velocity'] must be finite with shape {(n, 3)}")
        out["velocity"] = vel
    return out


def rotation_matrices(q: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotation matrices of unit quaternions (N, 4) wxyz."""
    w, x, y, z = q.T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        1,
    )


def extents(b: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(vertical half extent (N,), horizontal radius (N,)) of each body, world units."""
    r = rotation_matrices(b["quaternion"].astype(np.float64))
    size = b["size"].astype(np.float64)
    kind = b["kind"]
    # box: support along y of the rotated box; capsule: radius + |R_y,x| * half-length
    box_v = np.einsum("nj,nj->n", np.abs(r[:, 1, :]), size)
    box_h = np.einsum("nij,nj->ni", np.abs(r[:, [0, 2], :]), size).max(1)
    cap_v = size[:, 0] + np.abs(r[:, 1, 0]) * size[:, 1]
    cap_h = size[:, 0] + np.hypot(r[:, 0, 0], r[:, 2, 0]) * size[:, 1]
    vert = np.where(kind == BOX, box_v, np.where(kind == CAPSULE, cap_v, size[:, 0]))
    horiz = np.where(kind == BOX, box_h, np.where(kind == CAPSULE, cap_h, size[:, 0]))
    return vert, horiz
