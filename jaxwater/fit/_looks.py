"""Where the shipped target looks are: `looks_folder`.

Part of `jaxwater.fit`. The looks (``fitting/*.toml`` and their fitted ``*.json``) live at
the repository's root, not inside the package: a fit writes its result beside its TOML, and a
look is meant to be copied, edited and refit, which package data in an installed
``site-packages`` is not for. So they are found relative to the package (a checkout, or an
editable install, has ``fitting/`` beside ``jaxwater/``), then in the working directory and
the folders above it (a notebook opened in ``tutorials/`` or a copy of the repository), then
where ``JAXWATER_FITTING`` points.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["looks_folder"]

# A folder counts as the shipped looks when it holds this look.
_MARKER = "paper_spring20.toml"


def _candidates(cwd: Path) -> list[Path]:
    here = Path(__file__).resolve().parents[2]  # the folder that holds jaxwater/
    out = []
    env = os.environ.get("JAXWATER_FITTING")
    if env:
        out.append(Path(env).expanduser())
    out.append(here / "fitting")
    out += [d / "fitting" for d in (cwd, *cwd.parents)]
    return out


def looks_folder() -> Path:
    """The folder of the shipped target looks (``fitting/``: ``*.toml`` and ``*.json``).

    Looked for, in order: ``$JAXWATER_FITTING``, ``fitting/`` beside the installed package,
    then ``fitting/`` in the working directory or a folder above it. The first that holds
    the shipped looks wins.

    Raises:
        FileNotFoundError: none found; the message lists where it looked.
    """
    tried = _candidates(Path.cwd().resolve())
    for d in tried:
        if (d / _MARKER).is_file():
            return d
    raise FileNotFoundError(
        "the shipped target looks (fitting/) were not found; looked in "
        + ", ".join(str(d) for d in tried[:4])
        + " ...; clone the jaxwater repository (they sit in its fitting/ folder) or set "
        "JAXWATER_FITTING to that folder"
    )
