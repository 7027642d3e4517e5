"""Write a probe curve as the CSV a look's ``[target] curve`` reads (header ``t,depth``)."""

from __future__ import annotations

from pathlib import Path


def write_curve(path: Path, t, depth, digits: int = 6) -> Path:
    """``t,depth`` rows, t to 4 decimals and depth to ``digits``; returns ``path``."""
    rows = "\n".join(f"{a:.4f},{b:.{digits}f}" for a, b in zip(t, depth))
    path.write_text("t,depth\n" + rows + "\n")
    return path
