"""Target looks: TOML files naming a settling test, wanted metrics or a curve, free parameters.

Part of `jaxwater.fit`. The format is documented in ``fitting/README.md``. Every bad input
raises ValueError (or FileNotFoundError) naming the file, the key and, where the file has
one, the line.
"""

from __future__ import annotations

import csv
import dataclasses
import errno
import io
import math
import os
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._checks import MAX_STEPS, check_memory
from .._io import read_text
from .._mesh import grid_shape
from .._water import largest_stable_dt
from ._curve_metrics import METRICS
from ._settling import SettlingTest

__all__ = [
    "PARAMS",
    "Target",
    "load_curve",
    "load_target",
    "settling_test_from_table",
    "target_from_dict",
]

# The water parameters a target may free or fix, and their defaults (the paper's project).
PARAMS = ("spring", "damping", "force_offset", "dt")
DEFAULTS = {"spring": 20.0, "damping": 5.0, "force_offset": 1.0, "dt": 0.02}
# How close each wanted metric must be reached: (kind, amount); rel = fraction of the target.
TOLERANCES = {
    "sag": ("rel", 0.01),
    "peak": ("rel", 0.01),
    "overshoot": ("abs", 0.005),
    "settling_time": ("rel", 0.02),
    "period": ("rel", 0.01),
}
_SECTIONS = {
    "test": {f.name for f in dataclasses.fields(SettlingTest)},
    "target": set(METRICS) | {"curve", "curve_tolerance"},
    "free": set(PARAMS),
    "fixed": set(PARAMS),
    "start": set(PARAMS) | {"atlas"},
}
_TOP = {"name", "description"}
# The settled tail (the last 5 % of samples) and some margin must come after the settling time.
_SETTLE_MARGIN = 0.8
# A wanted metric is a value (sag = 0.6) or one bound ({ max = 0.01 } or { min = 0.2 }).
SIDES = ("max", "min")


@dataclass(frozen=True)
class Target:
    """A target look, checked.

    Attributes:
        name: short name (defaults to the file stem).
        test: the `SettlingTest` whose probe curve is matched.
        metrics: wanted exact metrics {name: value} (a subset of `METRICS`), or empty; for a
            one-sided metric the value is its bound.
        sides: {name: "max" | "min"} for the one-sided metrics (the metric must stay at most
            / at least its value); the others are wanted equal to their value.
        curve: (t, depth) float64 arrays to match as a whole, or None.
        free: {param: (lo, hi)} parameters the fit may move, within these bounds.
        fixed: {param: value} for the others.
        start: {param: value} optional start for free parameters.
        start_atlas: a look atlas (``.nc`` from `jaxwater.fit.sweep`) whose nearest point
            (by the wanted metrics) starts the fit, or None ([start] atlas = "file.nc").
        curve_tolerance: RMS curve residual (fraction of the curve's peak) that counts as met.
        path: the TOML file (None when built from a dict).
        raw: the parsed TOML, stored in the result for reference.
        description: free text.
    """

    name: str
    test: SettlingTest
    metrics: dict[str, float]
    curve: tuple[np.ndarray, np.ndarray] | None
    free: dict[str, tuple[float, float]]
    fixed: dict[str, float]
    start: dict[str, float] = field(default_factory=dict)
    curve_tolerance: float = 0.05
    path: Path | None = None
    raw: dict[str, Any] = field(default_factory=dict)
    description: str = ""
    sides: dict[str, str] = field(default_factory=dict)
    start_atlas: Path | None = None

    @property
    def warnings(self) -> tuple[str, ...]:
        """What the user should know before trusting a fit of this target (empty: nothing)."""
        eq = [k for k in self.metrics if k not in self.sides]
        if len(eq) > len(self.free):
            return (
                f"{len(eq)} wanted metrics ({', '.join(eq)}) for {len(self.free)} free "
                f"parameter(s) ({', '.join(self.free_names)}): the metrics compete, so "
                "unless they come from one real curve the fit can reach only a compromise "
                "(free one more parameter or make a metric one-sided)",
            )
        return ()

    def reached(self, metric: str, value: float) -> bool:
        """Whether ``value`` of a wanted metric counts as reached (within its tolerance)."""
        if not math.isfinite(value):
            return False
        want, tol = self.metrics[metric], self.tolerance(metric)
        side = self.sides.get(metric)
        if side == "max":
            return value <= want + tol
        if side == "min":
            return value >= want - tol
        return abs(value - want) <= tol

    def error(self, metric: str, value: float) -> float:
        """How far ``value`` is from the wanted metric (0 inside a one-sided bound)."""
        e = value - self.metrics[metric]
        side = self.sides.get(metric)
        if side == "max":
            return max(e, 0.0)
        if side == "min":
            return min(e, 0.0)
        return e

    @property
    def free_names(self) -> tuple[str, ...]:
        return tuple(p for p in PARAMS if p in self.free)

    def tolerance(self, metric: str) -> float:
        """Absolute tolerance for a wanted metric."""
        kind, amount = TOLERANCES[metric]
        return amount * abs(self.metrics[metric]) if kind == "rel" else amount

    def params_dict(self, values: dict[str, float] | None = None) -> dict[str, float]:
        """All four parameters: the fixed ones plus ``values`` for the free ones."""
        out = dict(self.fixed)
        out.update(values or {})
        return {k: float(out[k]) for k in PARAMS}


def _where(path, section, key, text) -> str:
    """'file', 'file: [section] key' plus ', line N' when the key is found in the text."""
    src = str(path) if path is not None else "<target>"
    if section is None and key is None:
        return src
    name = f"[{section}] {key}" if section and key else (f"[{section}]" if section else key)
    line = _line_of(text, section, key) if text else None
    return f"{src}: {name}" + (f" (line {line})" if line else "")


def _line_of(text: str, section: str | None, key: str | None) -> int | None:
    current = None
    for i, raw in enumerate(text.splitlines(), start=1):
        s = raw.strip()
        m = re.match(r"^\[\s*([A-Za-z0-9_.-]+)\s*\]", s)
        if m:
            current = m.group(1)
            if key is None and current == section:
                return i
            continue
        if key is not None and current == section and re.match(rf"^{re.escape(key)}\s*=", s):
            return i
    return None


def _number(v, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise ValueError(f"{where}: must be a number; got {v!r}")
    v = float(v)
    if not math.isfinite(v):
        raise ValueError(f"{where}: must be finite; got {v!r}")
    return v


def check_start(free: dict[str, tuple[float, float]], name: str, value: float, where: str) -> float:
    """A start value of free parameter ``name``, refused outside its [free] bound.

    One rule for a TOML ``[start]`` and a start given to `fit_batch` (``--start``)."""
    if name not in free:
        raise ValueError(f"{where}: only free parameters can have a start ({', '.join(free)})")
    lo, hi = free[name]
    x = float(value)
    if not (math.isfinite(x) and lo <= x <= hi):
        raise ValueError(f"{where}: start {x} is outside the bound [{lo}, {hi}] of [free] {name}")
    return x


def _unstable_key(raw: dict, box_hi: dict[str, float]) -> str:
    """The key to blame for an unstable box: the first of dt, spring, damping written in the
    file whose default (or lower bound) would make the box stable; else dt."""
    stable_with = {}
    for k in ("dt", "spring", "damping"):
        mine = raw.get("free", {}).get(k, raw.get("fixed", {}).get(k))
        if mine is None:
            continue
        trial = dict(box_hi)
        lo = mine[0] if isinstance(mine, list) and mine else mine
        trial[k] = min(DEFAULTS[k], float(lo)) if isinstance(lo, int | float) else DEFAULTS[k]
        s, c, h = trial["spring"], trial["damping"], trial["dt"]
        stable_with[k] = c * h < 1.0 and h * math.sqrt(s) < 2.0
    for k, ok in stable_with.items():
        if ok:
            return k
    return next(iter(stable_with), "dt")


def resolve_curve(name: str, base: Path, curve_dirs=(), where: str = "curve") -> Path:
    """The curve file ``name`` of a target in folder ``base``: relative to ``base`` (or to
    one of ``curve_dirs``, folders the user named), and after following links inside one of
    them. A target file is something people share: a curve outside those folders is refused
    (and never read), so a look cannot make jaxwater read ``../../etc/passwd``."""
    roots = [Path(base)] + [Path(d) for d in curve_dirs]
    tried = []
    for root in roots:
        cand = root / name
        tried.append(cand)
        if os.path.islink(cand) or cand.exists():
            break
    else:
        raise FileNotFoundError(
            f"{where}: curve file {name} does not exist in {' or '.join(map(str, roots))}"
        )
    try:
        real = cand.resolve(strict=True)
    except (RuntimeError, OSError):  # a symlink loop (RuntimeError on Python 3.11) or dangling
        if os.path.islink(cand) and not os.path.exists(cand):
            kind = "a symlink loop" if _is_loop(cand) else "a link to nothing"
            raise ValueError(f"{where}: curve file {cand} is {kind}") from None
        raise
    inside = [r for r in roots if real.is_relative_to(r.resolve())]
    if not inside:
        raise ValueError(
            f"{where}: curve file {name} lies outside the target's folder {roots[0]}"
            + (f" and --data {', '.join(map(str, roots[1:]))}" if len(roots) > 1 else "")
            + "; put it there, or name its folder with --data DIR"
        )
    if real.is_dir():
        raise IsADirectoryError(f"{where}: curve file {cand} is a folder, not a CSV file")
    return real


def _is_loop(p: Path) -> bool:
    try:
        os.stat(p)
    except OSError as e:
        return e.errno == errno.ELOOP
    return False


def load_curve(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a curve CSV with a header naming columns ``t`` (seconds) and ``depth`` (world units).

    Extra columns are ignored. Errors name the file and the line (never the file's
    contents): missing columns, a value that is not a number, NaN or infinity, times that do
    not strictly increase, a file that is not UTF-8.

    Returns:
        (t, depth) float64 arrays of one length >= 3.
    """
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(f"curve file {path} is a folder, not a CSV file")
    if os.path.islink(path) and not path.exists():
        kind = "a symlink loop" if _is_loop(path) else "a link to nothing"
        raise ValueError(f"curve file {path} is {kind}")
    if not path.is_file():
        raise FileNotFoundError(f"curve file {path} does not exist")
    rows = list(csv.reader(io.StringIO(read_text(path, "curve file"), newline="")))
    rows = [(i, r) for i, r in enumerate(rows, start=1) if r and not r[0].lstrip().startswith("#")]
    if not rows:
        raise ValueError(f"{path}: the curve file is empty (need a header 't,depth')")
    hline, header = rows[0]
    names = [h.strip().lower() for h in header]
    missing = [c for c in ("t", "depth") if c not in names]
    if missing:
        raise ValueError(
            f"{path}, line {hline}: missing column(s) {', '.join(missing)} in the header "
            f"(need columns t, depth)"
        )
    it, idep = names.index("t"), names.index("depth")
    t, y = [], []
    for line, r in rows[1:]:
        if len(r) <= max(it, idep):
            raise ValueError(f"{path}, line {line}: expected {len(names)} columns; got {len(r)}")
        for col, i, out in (("t", it, t), ("depth", idep, y)):
            try:
                v = float(r[i])
            except ValueError:
                raise ValueError(f"{path}, line {line}: column {col} is not a number") from None
            if not math.isfinite(v):
                raise ValueError(f"{path}, line {line}: column {col} is {v} (not finite)")
            out.append(v)
        if len(t) >= 2 and t[-1] <= t[-2]:
            raise ValueError(
                f"{path}, line {line}: times must strictly increase; t = {t[-1]} after {t[-2]}"
            )
    if len(t) < 3:
        raise ValueError(f"{path}: a curve needs at least 3 samples; got {len(t)}")
    return np.asarray(t), np.asarray(y)


def settling_test_from_table(ts: dict, path: Path | None = None, text: str = "") -> SettlingTest:
    """The `SettlingTest` of a TOML file's [test] table (a target's or a sweep's): the types
    here, the values checked by `SettlingTest` and the grid by `grid_shape`; errors name the
    file, the key and the line."""
    if not isinstance(ts, dict):
        raise ValueError(f"{_where(path, None, 'test', text)}: must be a table [test]")
    for kk in ts:
        if kk not in _SECTIONS["test"]:
            raise ValueError(
                f"{_where(path, 'test', kk, text)}: unknown key; allowed in [test]: "
                f"{', '.join(sorted(_SECTIONS['test']))}"
            )
    ts = dict(ts)
    for k in ("kind", "mass", "duration"):
        if k not in ts:
            raise ValueError(f"{_where(path, 'test', None, text)}: missing key {k}")
    for k, v in ts.items():
        w = _where(path, "test", k, text)
        if k == "pool":
            if not isinstance(v, list | tuple) or len(v) != 2:
                raise ValueError(f"{w}: must be [size_x, size_z] in world units; got {v!r}")
            ts[k] = tuple(_number(x, w) for x in v)
        elif k not in ("kind", "push", "shape"):
            ts[k] = _number(v, w)
    pool_only = [k for k in ("shape", "radius", "half_length", "height") if k in ts]
    if pool_only and ts["kind"] != "pool":
        raise ValueError(
            f'{_where(path, "test", pool_only[0], text)}: only a pool test (kind = "pool") '
            "has a body shape, radius, half_length or height"
        )
    try:
        test = SettlingTest(**ts)
    except ValueError as e:
        key = next((k for k in ts if str(e).startswith(f"test {k} ")), None)
        msg = str(e)[len(f"test {key} ") :] if key else str(e)
        raise ValueError(f"{_where(path, 'test', key, text)}: {msg}") from None
    grid_key = "spacing" if "spacing" in ts else ("pool" if "pool" in ts else None)
    try:
        grid_shape(test.pool, test.spacing)
    except ValueError as e:
        raise ValueError(
            f"{_where(path, 'test', grid_key, text)}: the grid {tuple(test.pool)} at spacing "
            f"{test.spacing:g} is not valid: {e}"
        ) from None
    return test


def load_target(path: str | Path, curve_dirs=()) -> Target:
    """Read and check a target TOML file (format: ``fitting/README.md``).

    Raises:
        FileNotFoundError: the file (or its curve file) does not exist.
        ValueError: not TOML, a missing or unknown key, a bad value; the message names the
            file, the key and the line.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"target file {path} does not exist")
    text = read_text(path, "target file")
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"{path}: not valid TOML: {e}") from None
    return target_from_dict(raw, path=path, text=text, curve_dirs=curve_dirs)


def free_and_fixed(raw: dict, path, text: str, defaults: dict[str, float]):
    """A look's ``[free]`` bounds and ``[fixed]`` values (``defaults`` for the rest), checked:
    (free {name: (low, high)}, fixed {name: value}, without the free names)."""
    free: dict[str, tuple[float, float]] = {}
    for k, v in raw["free"].items():
        w = _where(path, "free", k, text)
        if not isinstance(v, list) or len(v) != 2:
            raise ValueError(f"{w}: must be a bound [low, high]; got {v!r}")
        lo, hi = (_number(x, w) for x in v)
        if lo <= 0 or hi <= 0:
            raise ValueError(f"{w}: bounds must be > 0 (the fit works on a log scale); got {v!r}")
        if not lo < hi:
            raise ValueError(f"{w}: bound is empty, need low < high; got {v!r}")
        free[k] = (lo, hi)
    if not free:
        raise ValueError(f"{_where(path, 'free', None, text)}: name at least one parameter to fit")
    fixed = dict(defaults)
    for k, v in raw.get("fixed", {}).items():
        w = _where(path, "fixed", k, text)
        if k in free:
            raise ValueError(f"{w}: {k} is both free and fixed")
        fixed[k] = _number(v, w)
    for k in free:
        fixed.pop(k, None)
    return free, fixed


def target_from_dict(raw: dict, path: Path | None = None, text: str = "", curve_dirs=()):
    """Check a target given as a dict with the TOML file's structure (see `load_target`).

    A ``[target]`` that names ``frames`` gives a `FrameTarget` (a look given as a clip or a
    picture, ``jaxwater.fit._frames``); any other gives a `Target`. A curve file is looked
    up inside the target's folder (or the working folder without a path) and ``curve_dirs``
    only (`resolve_curve`)."""
    base = path.parent if path is not None else Path.cwd()
    if isinstance(raw.get("target"), dict) and "frames" in raw["target"]:
        from ._frames import frame_target_from_dict

        return frame_target_from_dict(raw, path=path, text=text)
    for k, v in raw.items():
        if k in _SECTIONS:
            if not isinstance(v, dict):
                raise ValueError(f"{_where(path, None, k, text)}: must be a table [{k}]")
            for kk in v:
                if kk not in _SECTIONS[k]:
                    raise ValueError(
                        f"{_where(path, k, kk, text)}: unknown key; allowed in [{k}]: "
                        f"{', '.join(sorted(_SECTIONS[k]))}"
                    )
        elif k not in _TOP:
            raise ValueError(
                f"{_where(path, None, k, text)}: unknown key; allowed at the top: "
                f"{', '.join(sorted(_TOP | set(_SECTIONS)))}"
            )
    for sec in ("test", "target", "free"):
        if sec not in raw:
            raise ValueError(f"{_where(path, None, None, text)}: missing table [{sec}]")

    # [test]
    test = settling_test_from_table(raw["test"], path, text)
    grid_key = (
        "spacing" if "spacing" in raw["test"] else ("pool" if "pool" in raw["test"] else None)
    )
    nx, nz = grid_shape(test.pool, test.spacing)  # checked by settling_test_from_table

    # [free], [fixed], [start]
    free, fixed = free_and_fixed(raw, path, text, DEFAULTS)
    start: dict[str, float] = {}
    start_atlas = None
    for k, v in raw.get("start", {}).items():
        w = _where(path, "start", k, text)
        if k == "atlas":
            if not isinstance(v, str) or not v.endswith(".nc"):
                raise ValueError(f"{w}: must be the path of an atlas .nc file; got {v!r}")
            start_atlas = base / v
            if not start_atlas.is_file():
                raise FileNotFoundError(f"{w}: atlas file {start_atlas} does not exist")
            continue
        if k not in free:
            raise ValueError(f"{w}: only free parameters can have a start ({', '.join(free)})")
        start[k] = check_start(free, k, _number(v, w), w)

    # The whole box must be stable (outside it the rollout diverges and the fit cannot recover).
    box_hi = {k: free.get(k, (fixed.get(k), fixed.get(k)))[1] for k in ("spring", "damping", "dt")}
    s, c, h = box_hi["spring"], box_hi["damping"], box_hi["dt"]
    if c * h >= 1.0 or h * math.sqrt(s) >= 2.0:
        key = _unstable_key(raw, box_hi)
        sec = "free" if key in free else "fixed"
        raise ValueError(
            f"{_where(path, sec, key, text)}: the box reaches an unstable update "
            f"(spring {s:g}, damping {c:g}, dt {h:g} needs damping*dt < 1 and dt*sqrt(spring) < 2;"
            f" the largest stable dt there is {largest_stable_dt(s, c):.4g} s)"
        )
    for k, v in fixed.items():
        if (k in ("spring", "dt") and v <= 0) or (k == "damping" and v < 0):
            raise ValueError(f"{_where(path, 'fixed', k, text)}: must be > 0; got {v}")

    # The fit keeps the trajectory of every step for its derivative: refuse up front what
    # cannot fit in memory (a duration of 1e7 s, a spacing of 0.003 on the paper's pool).
    dt_lo = free["dt"][0] if "dt" in free else fixed["dt"]
    n_steps = test.n_steps(dt_lo)
    where = _where(path, "test", "duration" if grid_key is None else grid_key, text)
    if n_steps > MAX_STEPS:
        raise ValueError(
            f"{where}: duration {test.duration:g} s at dt {dt_lo:g} s is {n_steps:.3g} steps; "
            f"at most {MAX_STEPS:.0e}"
        )
    try:
        check_memory(
            float(n_steps) * nx * nz * 6 * 4,
            f"a fit of {n_steps} steps on {nx} x {nz} vertices",
            "make [test] duration shorter or spacing larger",
        )
    except ValueError as e:
        raise ValueError(f"{where}: {e}") from None

    # [target]
    tg = raw["target"]
    wanted = {k: v for k, v in tg.items() if k in METRICS}
    curve = None
    curve_tol = 0.05
    if "curve_tolerance" in tg:
        curve_tol = _number(tg["curve_tolerance"], _where(path, "target", "curve_tolerance", text))
        if curve_tol <= 0:
            raise ValueError(f"{_where(path, 'target', 'curve_tolerance', text)}: must be > 0")
    if "curve" in tg:
        w = _where(path, "target", "curve", text)
        if wanted:
            raise ValueError(f"{w}: give either a curve or metrics, not both")
        if not isinstance(tg["curve"], str):
            raise ValueError(f"{w}: must be a CSV path relative to the target file")
        curve = load_curve(resolve_curve(tg["curve"], base, curve_dirs, w))
        if curve[0][-1] > test.duration + 1e-9:
            raise ValueError(
                f"{w}: the curve lasts {curve[0][-1]:g} s, longer than [test] duration "
                f"{test.duration:g} s"
            )
    elif not wanted:
        raise ValueError(
            f"{_where(path, 'target', None, text)}: name at least one of "
            f"{', '.join(METRICS)} or a curve"
        )
    metrics: dict[str, float] = {}
    sides: dict[str, str] = {}
    for k, v in wanted.items():
        w = _where(path, "target", k, text)
        if isinstance(v, dict):
            bad = [kk for kk in v if kk not in SIDES]
            if bad or len(v) != 1:
                raise ValueError(
                    f"{w}: a one-sided metric is {{ max = value }} or {{ min = value }} (one "
                    f"of them); got {v!r}"
                )
            ((side, v),) = v.items()
            sides[k] = side
        x = _number(v, w)
        if k == "overshoot" and x < 0:
            raise ValueError(f"{w}: must be >= 0 (a fraction); got {v!r}")
        if k != "overshoot" and x <= 0:
            raise ValueError(f"{w}: must be > 0; got {v!r}")
        if k == "sag" and test.kind not in ("landing", "pool"):
            raise ValueError(f"{w}: a {test.kind} test ends at rest (sag 0); use peak instead")
        if k == "overshoot" and test.kind == "impact":
            raise ValueError(f"{w}: an impact has no move to overshoot; use peak or period")
        if k == "settling_time" and sides.get(k) != "min" and x > _SETTLE_MARGIN * test.duration:
            raise ValueError(
                f"{w}: {x:g} s is too close to [test] duration {test.duration:g} s; the "
                f"horizon must exceed the settling time (make duration >= "
                f"{x / _SETTLE_MARGIN:.3g} s)"
            )
        metrics[k] = x
    name = raw.get("name", path.stem if path is not None else "target")
    if not isinstance(name, str):
        raise ValueError(f"{_where(path, None, 'name', text)}: must be a string")
    return Target(
        name=name,
        test=test,
        metrics=metrics,
        curve=curve,
        free=free,
        fixed=fixed,
        start=start,
        curve_tolerance=curve_tol,
        path=path,
        raw=raw,
        description=str(raw.get("description", "")),
        sides=sides,
        start_atlas=start_atlas,
    )
