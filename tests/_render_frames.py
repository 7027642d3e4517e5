"""The frames the image tests draw: the paper's pool at springs 10, 20 and 40 with three
bodies, stored as arrays (``images/pool_frames.npz``) so that the reference images test the
renderer alone, whatever the physics that produced them."""

from __future__ import annotations

from pathlib import Path

import numpy as np

import jaxwater as jw
from jaxwater.render import Frame

IMAGES = Path(__file__).parent / "images"
_DATA = np.load(IMAGES / "pool_frames.npz")
MESH = jw.grid_mesh((15.0, 20.0), 0.5)
WAVES = jw.Waves.paper()


def pool_frame(spring: int = 20, ripples=None) -> Frame:
    """The stored frame of the pool at this spring (10, 20 or 40), with the paper's waves."""
    k = f"spring{int(spring)}"
    bodies = {
        name.rsplit("/", 1)[1]: np.array(_DATA[name])
        for name in _DATA.files
        if name.startswith(f"{k}/bodies/")
    }
    return Frame(_DATA[f"{k}/vertices"], MESH, float(_DATA[f"{k}/t"]), WAVES, bodies, ripples)


def stored_waves() -> dict:
    """The wave arrays the frames were stored with (the paper's)."""
    return {name.split("/")[1]: _DATA[name] for name in _DATA.files if name.startswith("waves/")}
