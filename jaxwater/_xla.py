"""XLA CPU default for jaxwater's programs, set once before JAX starts its backend.

jaxwater's programs are long chains of small fused loops (a ~1k-vertex pool, a handful of
bodies). XLA CPU's concurrency-optimised schedule runs independent kernels side by side on
its thread pool; on a 2-core machine the synchronisation costs more than it gains there.
Measured (benchmarks/, one run each way): a whole-curve fit 0.23 -> 0.17 s, the 3-body paper
pool 3,980 -> 4,545 steps/s, the water rollout unchanged at 31 x 41 and 256 x 256.

The flag goes into ``XLA_FLAGS`` only when the user has not set it, when
``JAXWATER_XLA_DEFAULTS`` is not ``0``, and only for the jaxlib series it was measured on
(an unknown flag in XLA_FLAGS is a fatal error in XLA, so a newer jaxlib is left alone).
It has no effect if JAX's CPU backend was already started before jaxwater was imported.
"""

from __future__ import annotations

import os

FLAG = "--xla_cpu_enable_concurrency_optimized_scheduler=false"
_TESTED_SERIES = ("0.10.",)


def apply_defaults() -> bool:
    """Add `FLAG` to ``XLA_FLAGS`` if allowed (see the module docstring); True if added."""
    if os.environ.get("JAXWATER_XLA_DEFAULTS", "1") == "0":
        return False
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_cpu_enable_concurrency_optimized_scheduler" in flags:
        return False
    try:
        from importlib.metadata import version

        jaxlib_version = version("jaxlib")
    except Exception:  # no metadata: not a known jaxlib
        return False
    if not jaxlib_version.startswith(_TESTED_SERIES):
        return False
    os.environ["XLA_FLAGS"] = (flags + " " + FLAG).strip()
    return True


APPLIED = apply_defaults()  # at import: jaxwater/__init__.py imports this module first
