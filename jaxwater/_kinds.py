"""Body kind codes and the paper's body colours, shared by the physics and the renderer.

Below both `jaxwater.bodies` and `jaxwater.render` (it imports nothing), so each names
these once.
"""

from __future__ import annotations

__all__ = ["BOX", "CAPSULE", "PINK", "PURPLE", "SPHERE"]

SPHERE, CAPSULE, BOX = 0, 1, 2  # a body's ``kind``
PURPLE = (0.45, 0.20, 0.75)  # the paper's player
PINK = (0.95, 0.45, 0.70)  # the paper's pushed bodies
