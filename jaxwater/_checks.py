"""The checks the public constructors and runs share: values in the dtype that runs, limits,
memory, indices and finite states. One helper per concept; callers import it from here.

Physics-side module (numpy only). Why each check exists:

- In the dtype that runs. A value is checked after the cast to the compute dtype (float32
  unless ``jax_enable_x64``): a finite float64 such as 1e39 is inf in float32, and 1e-50 is 0,
  so a check in float64 would pass a value that the solver then uses as inf or 0.
  Subnormal values (below the dtype's smallest normal, 1.2e-38 in float32) are refused too:
  they lose precision and are flushed to zero on most hardware.
- Limits. A click or push force, a mass or a step count above these is refused with the
  limit in the message: such values overflow float32 in a few steps (a 1e10 N click turns
  the water into NaN), or would run for hours. The CLI uses the same constants.
- Memory. A grid, a trajectory record or a fit whose arrays would not fit in the memory
  available now is refused up front, saying how much it needs, instead of failing later
  with RESOURCE_EXHAUSTED after minutes of work.
"""

from __future__ import annotations

import math
import os

import numpy as np

__all__ = [
    "MAX_CLICK_FORCE",
    "MAX_GRAVITY",
    "MAX_MASS",
    "MAX_PUSH_FORCE",
    "MAX_STEPS",
    "MIN_DT",
    "IndexRangeError",
    "NonFiniteError",
    "available_memory",
    "check_index",
    "check_memory",
    "env_flag",
    "first_nonfinite",
    "flag_word",
    "format_bytes",
    "in_dtype",
]

MAX_CLICK_FORCE = 1000.0  # newtons: a click (scene.advance/step/Controls, `play --click-force`)
MAX_PUSH_FORCE = 1.0e6  # newtons: one entry of `Pushes.forces`
MAX_MASS = 1.0e4  # kg: one body (its weight m g = 98 kN pushes the water 1e4 times a 1 kg body)
MAX_GRAVITY = 1.0e3  # world units / s^2 (100 g)
MAX_STEPS = 10**9  # steps of one run (int32 counters; 10^9 water steps take hours)
MIN_DT = 1.0e-6  # seconds: below, u += v dt moves nothing in float32 and a second needs 1e6 steps


_ON = ("1", "true", "yes", "on")
_OFF = ("0", "false", "no", "off")


def flag_word(raw: str) -> bool | None:
    """True for an on word (1, true, yes, on), False for an off word (0, false, no, off), in
    any case and with spaces around; None for anything else. The one parser of on/off words
    (`env_flag`, and ``JAXWATER_CACHE`` in `jaxwater.fit._cache`)."""
    raw = raw.strip().lower()
    if raw in _ON:
        return True
    if raw in _OFF:
        return False
    return None


def env_flag(name: str, default: bool) -> bool:
    """The on/off environment variable ``name``: 1/0, true/false, yes/no or on/off (any
    case); unset or empty gives ``default``, anything else is refused by name."""
    raw = os.environ.get(name, "").strip().lower()
    if not raw:
        return default
    flag = flag_word(raw)
    if flag is None:
        raise ValueError(f"{name} must be one of 1/0, true/false, yes/no, on/off; got {raw!r}")
    return flag


class NonFiniteError(ValueError):
    """A run produced a non-finite (NaN or inf) state; the message names the step and the
    likely cause. ``step`` is the first bad step (1-based: the state after that many steps)."""

    def __init__(self, message: str, step: int | None = None):
        super().__init__(message)
        self.step = step


def in_dtype(name: str, value, dtype, unit: str = "") -> np.ndarray:
    """``value`` cast to ``dtype`` as a NumPy array, refused by name if the cast is not faithful.

    Refuses (ValueError) a value that is not finite, becomes inf in ``dtype`` (overflow), or
    is non-zero but below ``dtype``'s smallest normal number (underflow to 0 or a subnormal).
    A TypeError names ``name`` when ``value`` is not a number. Range checks stay with the
    caller, on the returned (cast) values.
    """
    unit = f" ({unit})" if unit else ""
    try:
        wide = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a number{unit}; got {value!r}") from None
    fi = np.finfo(dtype)
    bad = ~np.isfinite(wide)
    if bad.any():
        raise ValueError(f"{name} must be finite{unit}; got {_first(wide, bad)}")
    with np.errstate(over="ignore", under="ignore"):
        cast = wide.astype(dtype)
    over = ~np.isfinite(cast)
    if over.any():
        raise ValueError(
            f"{name}{unit} = {_first(wide, over)} overflows {np.dtype(dtype).name} (largest "
            f"{float(fi.max):.3g})"
        )
    under = (wide != 0) & (np.abs(cast) < fi.tiny)
    if under.any():
        raise ValueError(
            f"{name}{unit} = {_first(wide, under)} underflows {np.dtype(dtype).name} (smallest "
            f"normal {float(fi.tiny):.3g})"
        )
    return cast


def _first(a: np.ndarray, mask: np.ndarray) -> str:
    """The first element of ``a`` where ``mask`` holds, with its index when a is an array."""
    if a.ndim == 0:
        return f"{float(a)!r}"
    idx = tuple(int(i) for i in np.argwhere(mask)[0])
    return f"{float(a[idx])!r} (at index {idx if len(idx) > 1 else idx[0]})"


class IndexRangeError(IndexError, ValueError):
    """An index outside its range (`check_index`): an IndexError, and a ValueError too (what
    `check_index` raised before, so ``except ValueError`` still catches it)."""


def check_index(name: str, indices, n: int) -> np.ndarray:
    """Integer ``indices`` as an int64 array, each in [0, n); else an error naming them:
    TypeError when they are not integers, IndexRangeError (IndexError) when one is out of
    range.

    JAX clamps an index that is out of range, so an unchecked one silently reads another
    element (``probe(10**6)`` would record the last vertex).
    """
    try:
        a = np.asarray(indices)
    except (TypeError, ValueError, OverflowError):
        raise TypeError(f"{name} must be integers; got {indices!r}") from None
    if a.size == 0:
        return a.astype(np.int64)
    if a.dtype == object and all(_is_int(x) for x in a.flat):
        # Python ints beyond int64 (10**30): out of range, as n fits an int64
        v = next(x for x in a.flat if not 0 <= x < n)
        raise IndexRangeError(f"{name} must be in [0, {n}); got {int(v)}")
    if a.dtype == bool or not np.issubdtype(a.dtype, np.integer):
        raise TypeError(f"{name} must be integers; got {indices!r}")
    bad = (a < 0) | (a >= n)
    if bad.any():
        v = a[tuple(np.argwhere(bad)[0])] if a.ndim else a
        raise IndexRangeError(f"{name} must be in [0, {n}); got {int(v)}")
    return a.astype(np.int64)


def _is_int(x) -> bool:
    return isinstance(x, int | np.integer) and not isinstance(x, bool | np.bool_)


def available_memory() -> int | None:
    """Bytes of memory available to this process now (Linux MemAvailable), or None."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        import os

        return int(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return None


def format_bytes(n: float) -> str:
    """1.5e9 -> '1.4 GiB'."""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024 or unit == "PiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} PiB"  # pragma: no cover


def check_memory(nbytes: float, what: str, fix: str) -> None:
    """Refuse (ValueError) work whose arrays need more than the memory available now.

    Args:
        nbytes: bytes the work needs (an estimate of its largest arrays).
        what: what needs them, for the message ("rollout(..., 3000000, record='state')").
        fix: what the user can change ("record a probe, or record every k-th step").
    """
    avail = available_memory()
    if math.isfinite(nbytes) and (avail is None or nbytes <= avail):
        return
    raise ValueError(
        f"{what} needs about {format_bytes(nbytes)} of memory, and "
        f"{'an unknown amount' if avail is None else format_bytes(avail)} is available: {fix}"
    )


def first_nonfinite(flags) -> int | None:
    """Index of the first False in a 1-D array of 'all finite' flags, or None if all hold."""
    f = np.asarray(flags, bool).ravel()
    bad = np.flatnonzero(~f)
    return int(bad[0]) if bad.size else None
