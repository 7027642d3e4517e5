"""Start-up cache for the CLI and notebooks: JAX's persistent compile cache, plus the fit's
traced programs saved with `jax.export`.

Part of `jaxwater.fit`. With only the compile cache a second process still traces the fit
(optimistix's Levenberg-Marquardt and NelderMead, vmapped over starts: seconds of Python)
before it can look up the compiled code. So `enable_compilation_cache` also turns on a
cache of exported programs: the first process serialises each traced fit program
(`jax.export`, StableHLO) into ``<cache>/exported``; a later process deserialises it (no
tracing) and its compiled code comes from the compile cache. Entries are keyed by the
program's name and static spec, argument shapes and dtypes, the backend, the jax and jaxlib
versions and a hash of jaxwater's own source, so any change of code or versions makes new
entries instead of reusing stale ones. A damaged entry is ignored and written again.
"""

from __future__ import annotations

import hashlib
import os
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["cache_disabled", "cached_jit", "default_cache_dir", "enable_compilation_cache"]

_ENABLED: Path | None = None
_LOADED: dict[str, Callable] = {}  # key -> jitted call of the exported program
STATS = {"exported": 0, "loaded": 0, "traced": 0}  # this process's counts (for tests)


def cache_disabled() -> bool:
    """True when the user turned jaxwater's on-disk caches off (``JAXWATER_CACHE=off``)."""
    return os.environ.get("JAXWATER_CACHE", "").strip().lower() == "off"


def default_cache_dir() -> Path:
    """jaxwater's one cache folder, shared by `jaxwater play` and the fits:
    ``$JAXWATER_CACHE`` (a folder; ``off`` turns the caches off), else ``$JAXWATER_CACHE_DIR``
    (its older name, still read), else ``$XDG_CACHE_HOME/jaxwater/jax``, else
    ``~/.cache/jaxwater/jax``."""
    for name in ("JAXWATER_CACHE", "JAXWATER_CACHE_DIR"):
        env = os.environ.get(name, "").strip()
        if env and env.lower() != "off":
            return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "jaxwater" / "jax"


def enable_compilation_cache(path: str | os.PathLike | None = None) -> Path | None:
    """Turn on JAX's persistent compilation cache (every compiled program is kept) and the
    cache of the fit's exported programs (in ``<path>/exported``).

    Args:
        path: the cache folder; default `default_cache_dir()` (per user). Without a path,
            ``JAXWATER_CACHE=off`` leaves the caches off and returns None.

    Returns:
        The folder used (None when turned off). Calling again with another path moves the
        cache there.
    """
    global _ENABLED
    import jax

    if path is None and cache_disabled():
        return None
    folder = Path(path) if path is not None else default_cache_dir()
    folder.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(folder))
    # Keep everything: the fit's programs compile in 0.1-5 s each, all worth keeping.
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    if folder != _ENABLED:
        _LOADED.clear()
    _ENABLED = folder
    return folder


_SOURCE_HASH: str | None = None


def _source_hash() -> str:
    """sha256 of jaxwater's Python sources (a code change must not reuse old programs)."""
    global _SOURCE_HASH
    if _SOURCE_HASH is None:
        root = Path(__file__).resolve().parents[1]
        h = hashlib.sha256()
        for f in sorted(root.rglob("*.py")):
            h.update(str(f.relative_to(root)).encode())
            h.update(f.read_bytes())
        _SOURCE_HASH = h.hexdigest()
    return _SOURCE_HASH


def _key(name: str, spec: Any, args) -> str:
    import jax
    import jaxlib

    leaves, tree = jax.tree_util.tree_flatten(args)
    shapes = [(tuple(x.shape), str(x.dtype)) for x in leaves]
    text = repr(
        (
            name,
            spec,
            str(tree),
            shapes,
            jax.default_backend(),
            jax.__version__,
            jaxlib.__version__,
            _source_hash(),
        )
    )
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def cached_jit(name: str, spec: Any, fn: Callable) -> Callable:
    """``jax.jit(fn)``, saved with `jax.export` across processes when the cache is on.

    Args:
        name: the program's name (part of the key).
        spec: a hashable, repr-stable description of everything static in ``fn``.
        fn: a function of array pytrees only (no static arguments), returning arrays.

    Returns:
        call(*args): with the cache off, the plain jitted ``fn``; with it on, the exported
        program for these argument shapes, loaded from disk or exported and saved first.
    """
    import jax

    plain = jax.jit(fn)

    def call(*args):
        if _ENABLED is None:
            return plain(*args)
        key = _key(name, spec, args)
        run = _LOADED.get(key)
        if run is None:
            run = _load_or_export(key, fn, args)
            _LOADED[key] = run
        return run(*args)

    return call


def _load_or_export(key: str, fn: Callable, args) -> Callable:
    import jax
    from jax import export

    from .._io import write_bytes

    path = _ENABLED / "exported" / f"{key}.jaxexport"
    if path.exists():
        try:
            exp = export.deserialize(bytearray(path.read_bytes()))
            STATS["loaded"] += 1
            return _first_call_light(jax.jit(exp.call), exp)
        except Exception:  # a damaged or foreign entry: trace again and replace it
            pass
    structs = jax.tree_util.tree_map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype), args)
    STATS["traced"] += 1
    jitted = jax.jit(fn)
    # Custom calls (LAPACK kernels, say) have no cross-version guarantee; the key pins the
    # exact jax and jaxlib versions, so allow those a program uses. The fit's own programs
    # hold none (see _small_qr and _first_call_light).
    text = jitted.lower(*structs).as_text()
    targets = sorted(set(re.findall(r"custom_call @([\w.$-]+)", text)))
    checks = [export.DisabledSafetyCheck.custom_call(t) for t in targets]
    exp = export.export(jitted, disabled_checks=checks)(*structs)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_bytes(path, bytes(exp.serialize()))
    STATS["exported"] += 1
    return _first_call_light(jax.jit(exp.call), exp)


def _first_call_light(run: Callable, exp) -> Callable:
    """``run`` whose first call (when the program is lowered) skips JAX's LAPACK set-up if
    the exported program holds no custom calls at all.

    Calling an exported program initialises JAX's LAPACK kernels whatever the program
    holds, and that imports scipy.linalg: ~0.5 s of a second process's start-up. The fit's
    programs hold no LAPACK calls (their small QR solves are plain JAX ops, `_small_qr`),
    which the export records: every custom call it found is in its disabled checks. A
    LAPACK lowering elsewhere still initialises LAPACK itself (jaxlib's
    `prepare_lapack_call`), so nothing else changes. Without that record, or if JAX's
    internals differ, the first call is the plain one.
    """
    if exp.disabled_safety_checks:
        return run
    try:
        from jax._src.lax import linalg
    except ImportError:
        return run
    if not callable(getattr(linalg, "initialize_lapack", None)):
        return run
    done = False

    def call(*args):
        nonlocal done
        if done:
            return run(*args)
        saved = linalg.initialize_lapack
        linalg.initialize_lapack = _no_op
        try:
            out = run(*args)
        finally:
            linalg.initialize_lapack = saved
        done = True
        return out

    return call


def _no_op() -> None:
    return None
