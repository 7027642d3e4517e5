"""JAX's persistent compilation cache, for the fits, the notebooks and `jaxwater play`.

Part of `jaxwater.fit`; the one place that turns the cache on (play imports it from here). A fit compiles a few programs (the solver, the coarse scan of the box,
the fresh-rollout check) that take seconds each; with the cache on, a later process finds
their compiled code on disk instead of compiling again. It still traces them (Python), which
JAX's cache cannot skip. Everything here goes through `jax.config`.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["cache_disabled", "default_cache_dir", "enable_compilation_cache"]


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
        The folder used (None when turned off, or when the default folder cannot be made, as
        in a read-only home: then every process compiles, as without a cache). Calling again
        with another path moves the cache there.
    """
    import jax
    from jax.experimental.compilation_cache import compilation_cache

    if path is None:
        if os.environ.get("JAX_COMPILATION_CACHE_DIR") or jax.config.jax_compilation_cache_dir:
            return Path(jax.config.jax_compilation_cache_dir)
        if cache_disabled():
            return None
    folder = Path(path) if path is not None else default_cache_dir()
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        if path is not None:
            raise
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
