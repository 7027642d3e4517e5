"""JAX's persistent compilation cache, for the fits, the notebooks and `jaxwater play`.

Part of `jaxwater.fit`; the one place that turns the cache on (play imports it from here). A fit compiles a few programs (the solver, the coarse scan of the box,
the fresh-rollout check) that take seconds each; with the cache on, a later process finds
their compiled code on disk instead of compiling again. It still traces them (Python), which
JAX's cache cannot skip. Everything here goes through `jax.config`.

The folder holds native code that this process will run: it must be writable only by the
user (a new folder is made with mode 0700). A folder that cannot be used (a file, not
writable, under a file) is not an error: jaxwater says so once on stderr and runs without
the cache (`usable_cache_dir`).

JAX names each entry by a hash of everything that goes into the compilation (the program,
the compile options, the jax/jaxlib versions and the device), so an entry cannot be found
for another program. What JAX does not do is check an entry's own bytes: a truncated entry
(a process killed while JAX wrote it) is reported by a warning on every later read and is
never rewritten (JAX skips writing a key whose file exists). JAX 0.10 offers no public
setting to verify or replace entries (`jax.config` has only the folder, size limits and
``jax_raise_persistent_cache_errors``), and jaxwater does not reach into JAX's private cache
format; the fix for a damaged cache is to delete the folder (it is rebuilt on the next run).
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

__all__ = ["cache_disabled", "default_cache_dir", "enable_compilation_cache", "usable_cache_dir"]

_warned: set[str] = set()


def usable_cache_dir(folder: str | os.PathLike) -> Path | None:
    """``folder`` made if missing (mode 0700) and checked by writing a file in it; None,
    after one line on stderr (once per folder and process), when it cannot be used."""
    folder = Path(folder)
    why = None
    try:
        folder.mkdir(mode=0o700, parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".probe-", dir=folder)
        os.close(fd)
        os.unlink(probe)
    except FileExistsError:
        why = "it is a file, not a folder"
    except NotADirectoryError:
        why = "a part of the path is a file, not a folder"
    except OSError as e:
        why = f"it cannot be written ({e.strerror or type(e).__name__})"
    if why is None:
        return folder
    if str(folder) not in _warned:
        _warned.add(str(folder))
        print(
            f"jaxwater: warning: the cache folder {folder} cannot be used: {why}; running "
            "without the compilation cache (set JAXWATER_CACHE to a folder you can write, or "
            "to off)",
            file=sys.stderr,
        )
    return None


def cache_disabled() -> bool:
    """True when the user turned jaxwater's on-disk cache off (``JAXWATER_CACHE=off``)."""
    return os.environ.get("JAXWATER_CACHE", "").strip().lower() == "off"


def default_cache_dir() -> Path:
    """jaxwater's one cache folder, shared by `jaxwater play` and the fits:
    ``$JAXWATER_CACHE`` (a folder; ``off`` turns the cache off), else ``$JAXWATER_CACHE_DIR``
    (its older name, still read), else ``$XDG_CACHE_HOME/jaxwater/jax``, else
    ``~/.cache/jaxwater/jax``."""
    for name in ("JAXWATER_CACHE", "JAXWATER_CACHE_DIR"):
        env = os.environ.get(name, "").strip()
        if env and env.lower() != "off":
            return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "jaxwater" / "jax"


def enable_compilation_cache(path: str | os.PathLike | None = None) -> Path | None:
    """Turn on JAX's persistent compilation cache, keeping every compiled program.

    Args:
        path: the cache folder; default `default_cache_dir()` (per user). Without a path,
            ``JAXWATER_CACHE=off`` leaves the cache off and returns None, and a cache already
            set up (``JAX_COMPILATION_CACHE_DIR``, or an earlier call) is kept as it is.

    Returns:
        The folder used (None when turned off, or when the folder cannot be used: then one
        warning on stderr and no cache, see `usable_cache_dir`). Calling again with another
        path moves the cache there.
    """
    import jax
    from jax.experimental.compilation_cache import compilation_cache

    if path is None:
        if os.environ.get("JAX_COMPILATION_CACHE_DIR") or jax.config.jax_compilation_cache_dir:
            return Path(jax.config.jax_compilation_cache_dir)
        if cache_disabled():
            return None
    folder = usable_cache_dir(Path(path) if path is not None else default_cache_dir())
    if folder is None:
        return None
    if jax.config.jax_compilation_cache_dir != str(folder):
        # JAX opens its cache once, at the first compile after a folder is set; forget the
        # open one so that the next compile opens this folder.
        compilation_cache.reset_cache()
        compilation_cache.set_cache_dir(str(folder))
    # Keep everything: the fit's programs compile in 0.1-5 s each, all worth keeping.
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return folder
