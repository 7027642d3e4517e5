"""Look atlases: a settling test swept over a grid of parameters, sharded over JAX's devices.

Part of `jaxwater.fit`. ``sweep(test, grid)`` runs the test's full-mesh rollout at every
point of a grid over spring, damping, force_offset, mass and wave_speed, and measures each
curve with the fit's own code: the rollout is `_settling.probe_curve` (the one the fit
solves), the metrics `_curve_metrics.exact_metrics`, the "never settles" rule the fit's
(`_solve.unsettled`), and the surface measures the Figure 5 study's
(`jaxwater.experiments.surface_measures`: flipped triangles, steepest slope, roughness).

Scale comes from JAX's own runtime, no scheduler of ours: the points run in chunks; each
chunk's batch axis is placed on a `jax.sharding.Mesh` of every device JAX sees
(`jax.devices()`: the local CPU or GPU devices, or every host's after
`jax.distributed.initialize`) with a `NamedSharding`, the chunk padded to a multiple of the
device count, and one jitted `vmap` runs it. Memory is bounded by the chunk: a chunk's
results are a few numbers per point, written to a chunk file and dropped.

Resuming: with ``out``, each finished chunk is written atomically (temporary file, fsync,
rename) to ``OUT.parts/``, carrying the sweep's key (a hash of the test, grid, fixed values
and code version); a chunk file that is missing, unreadable, truncated or of another sweep
is (re)computed, never trusted. The final file is written atomically too.

The file format is NetCDF (version 3, classic), written with SciPy's `scipy.io.netcdf_file`
(SciPy is already a dependency, so the atlas adds none): an atlas is a regular grid, and
NetCDF keeps it as an N-dimensional array per metric with one coordinate variable per swept
parameter, ``units`` and ``long_name`` attributes on each (CF conventions), and the sweep's
settings as global attributes. ``xarray.open_dataset(path)`` reads it as a Dataset where
xarray is installed; `load_atlas` reads it back without xarray. A table format (Parquet)
would flatten the grid and need pyarrow.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from .._io import atomic_path
from ._curve_metrics import METRICS

__all__ = [
    "AXES",
    "MEASURES",
    "UNITS",
    "Atlas",
    "SweepSpec",
    "grid_axes",
    "load_atlas",
    "load_sweep",
    "sweep",
]

# The parameters a grid may sweep (and `fixed` may set), in the order of a point's row.
AXES = ("spring", "damping", "force_offset", "mass", "wave_speed")
# What is measured at each point, in file order.
MEASURES = METRICS + ("max_flipped", "steepest_slope", "roughness", "stable", "never_settles")
UNITS = {
    "spring": "1/s^2",
    "damping": "1/s",
    "force_offset": "world units",
    "mass": "kg",
    "wave_speed": "world units/s",
    "dt": "s",
    "sag": "world units",
    "peak": "world units",
    "overshoot": "1 (fraction of the move)",
    "settling_time": "s",
    "period": "s",
    "max_flipped": "triangles",
    "steepest_slope": "degrees",
    "roughness": "1/world units",
    "stable": "1 (flag)",
    "never_settles": "1 (flag)",
}
LONG_NAMES = {
    "sag": "resting depth under the body (mean of the last 5 % of samples)",
    "peak": "largest depth under the body",
    "overshoot": "overshoot past the resting depth",
    "settling_time": "time to stay in the 2 % band (nan: never within the run)",
    "period": "period of the oscillation (nan: no two upward crossings)",
    "max_flipped": "most triangles inverted (normal y <= 0) at one step; -1 if not stable",
    "steepest_slope": "steepest face slope over the run",
    "roughness": "largest RMS discrete Laplacian of the heights over the run",
    "stable": "1: the update is stable (largest_stable_dt > dt) and the rollout stays finite",
    "never_settles": "1: not settled within 0.8 of the duration (the fit's rule)",
}
DEFAULTS = {"spring": 20.0, "damping": 5.0, "force_offset": 1.0, "wave_speed": 0.0, "dt": 0.02}
# (test, what is allowed, predicate) per parameter.
_RANGE = {
    "spring": ("> 0 (1/s^2)", lambda v: v > 0),
    "damping": (">= 0 (1/s)", lambda v: v >= 0),
    "force_offset": ("finite (world units)", lambda v: True),
    "mass": ("> 0 (kg)", lambda v: v > 0),
    "wave_speed": (">= 0 (world units/s)", lambda v: v >= 0),
    "dt": ("> 0 (s)", lambda v: v > 0),
}
_FORMAT = 1  # bump when what a point measures changes: old chunk files are then redone
MAX_POINTS = 10**8


def _number(v, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float | np.integer | np.floating):
        raise ValueError(f"{where}: must be a number; got {v!r}")
    v = float(v)
    if not math.isfinite(v):
        raise ValueError(f"{where}: must be finite; got {v!r}")
    return v


def _checked_value(name: str, v, where: str) -> float:
    x = _number(v, where)
    allowed, ok = _RANGE[name]
    if not ok(x):
        raise ValueError(f"{where}: {name} must be {allowed}; got {x:g}")
    return x


def _count(v, where: str) -> int:
    if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 1:
        raise ValueError(f"{where}: the number of points must be an integer >= 1; got {v!r}")
    return int(v)


def _axis(name: str, spec) -> np.ndarray:
    """One axis of the grid from a list, {lin = [lo, hi, n]}, {log = [lo, hi, n]} or
    {range = [start, stop, step]} (stop included when it falls on a step)."""
    where = f"grid {name}"
    if isinstance(spec, list | tuple | np.ndarray):
        vals = [_checked_value(name, v, f"{where}[{i}]") for i, v in enumerate(spec)]
        if not vals:
            raise ValueError(f"{where}: give at least one value")
    elif isinstance(spec, dict):
        if len(spec) != 1 or next(iter(spec)) not in ("lin", "log", "range"):
            raise ValueError(
                f"{where}: a range is {{lin = [low, high, n]}}, {{log = [low, high, n]}} or "
                f"{{range = [start, stop, step]}}; got {spec!r}"
            )
        ((how, args),) = spec.items()
        if not isinstance(args, list | tuple) or len(args) != 3:
            raise ValueError(f"{where}: {how} takes [a, b, n_or_step]; got {args!r}")
        lo = _checked_value(name, args[0], f"{where} {how}[0]")
        hi = _checked_value(name, args[1], f"{where} {how}[1]")
        if how == "range":
            step = _number(args[2], f"{where} range[2]")
            if step <= 0 or hi < lo:
                raise ValueError(f"{where}: range needs start <= stop and step > 0; got {args!r}")
            n = int(math.floor((hi - lo) / step + 1e-9)) + 1
            if n > MAX_POINTS:
                raise ValueError(f"{where}: {n} points is more than {MAX_POINTS}")
            vals = list(lo + step * np.arange(n))
        else:
            n = _count(args[2], f"{where} {how}[2]")
            if n > 1 and not lo < hi:
                raise ValueError(f"{where}: {how} needs low < high; got {args!r}")
            if how == "log":
                if lo <= 0:
                    raise ValueError(f"{where}: log needs low > 0; got {lo:g}")
                vals = list(np.geomspace(lo, hi, n))
            else:
                vals = list(np.linspace(lo, hi, n))
    else:
        raise ValueError(
            f"{where}: give a list of values or a range ({{lin|log = [low, high, n]}}, "
            f"{{range = [start, stop, step]}}); got {spec!r}"
        )
    arr = np.asarray(vals, float)
    if np.any(np.diff(arr) <= 0):
        raise ValueError(f"{where}: values must strictly increase; got {arr.tolist()}")
    return arr


def grid_axes(grid: dict[str, Any]) -> dict[str, np.ndarray]:
    """Check a grid and return its axes {name: (n,) float64}, in the order given.

    Keys: any of `AXES`; values: a list, ``{"lin": [lo, hi, n]}``, ``{"log": [lo, hi, n]}``
    (geometric) or ``{"range": [start, stop, step]}``. Errors name the key and the range.
    """
    if not isinstance(grid, dict) or not grid:
        raise ValueError(f"grid must name at least one of {', '.join(AXES)}; got {grid!r}")
    axes = {}
    for k, spec in grid.items():
        if k not in AXES:
            raise ValueError(f"grid {k}: not a sweepable parameter; allowed: {', '.join(AXES)}")
        axes[k] = _axis(k, spec)
    n = math.prod(len(a) for a in axes.values())
    if n > MAX_POINTS:
        raise ValueError(f"grid: {n} points is more than {MAX_POINTS}")
    return axes


def _test_dict(test) -> dict[str, Any]:
    return {f.name: getattr(test, f.name) for f in dataclasses.fields(test)}


@dataclasses.dataclass(frozen=True)
class Atlas:
    """A swept grid of looks.

    Attributes:
        axes: {parameter: (n_i,) values}, the grid's dimensions in order.
        data: {measure: array of the grid's shape} for every name in `MEASURES`.
        fixed: the parameters not swept {name: value}, dt included.
        test: the settling test's fields.
        key: the sweep's identity (hash of what fixes its results).
    """

    axes: dict[str, np.ndarray]
    data: dict[str, np.ndarray]
    fixed: dict[str, float]
    test: dict[str, Any]
    key: str

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(a) for a in self.axes.values())

    def point(self, index) -> dict[str, float]:
        """All parameters (swept and fixed) of the point at a grid ``index`` (tuple or flat)."""
        idx = np.unravel_index(index, self.shape) if np.ndim(index) == 0 else tuple(index)
        out = {k: float(a[i]) for (k, a), i in zip(self.axes.items(), idx)}
        return {**self.fixed, **out}

    def measures(self, index) -> dict[str, float]:
        """The measures at a grid ``index`` (tuple or flat)."""
        idx = np.unravel_index(index, self.shape) if np.ndim(index) == 0 else tuple(index)
        return {k: float(v[idx]) for k, v in self.data.items()}

    def nearest(self, wanted: dict[str, float], tolerances=None, at=None) -> dict[str, float]:
        """The stable, settling point whose metrics are closest to ``wanted``
        (sum of squared errors, each over its tolerance; default 5 % of the wanted value).
        ``at`` {swept parameter: value} keeps to the grid values nearest those.

        Returns all parameters of that point (`point`); ValueError when none qualifies.
        """
        bad = [k for k in wanted if k not in METRICS]
        if bad:
            raise ValueError(f"wanted metrics must be among {', '.join(METRICS)}; got {bad}")
        tol = dict(tolerances or {})
        cost = np.zeros(self.shape)
        for k, v in wanted.items():
            s = tol.get(k, max(abs(float(v)), 1e-3) * 0.05)
            cost = cost + ((self.data[k] - float(v)) / s) ** 2
        ok = (self.data["stable"] == 1) & (self.data["never_settles"] == 0) & np.isfinite(cost)
        for k, v in (at or {}).items():
            if k in self.axes:
                a = self.axes[k]
                near = np.arange(len(a)) == int(np.argmin(np.abs(a - float(v))))
                shape = [1] * len(self.axes)
                shape[list(self.axes).index(k)] = len(a)
                ok = ok & near.reshape(shape)
        if not np.any(ok):
            raise ValueError("no stable, settling point of the atlas has those metrics")
        return self.point(int(np.argmin(np.where(ok, cost, np.inf))))

    def to_netcdf(self, path) -> Path:
        """Write the atlas as NetCDF-3 (atomically): one variable per measure over the axes."""
        from scipy.io import netcdf_file

        path = Path(path)
        with atomic_path(path) as tmp:
            with netcdf_file(tmp, "w", version=2) as f:
                f.Conventions = "CF-1.8"
                f.title = "jaxwater look atlas"
                f.jaxwater_key = self.key
                f.jaxwater_test = json.dumps(self.test)
                f.jaxwater_fixed = json.dumps(self.fixed)
                for k, a in self.axes.items():
                    f.createDimension(k, len(a))
                    v = f.createVariable(k, "d", (k,))
                    v[:] = a
                    v.units = UNITS[k]
                    v.long_name = k.replace("_", " ")
                dims = tuple(self.axes)
                for k in MEASURES:
                    arr = self.data[k]
                    typ = "i" if k == "max_flipped" else ("b" if arr.dtype == np.int8 else "d")
                    v = f.createVariable(k, typ, dims)
                    v[:] = arr
                    v.units = UNITS[k]
                    v.long_name = LONG_NAMES[k]
        return path  # atomic_path fsyncs the file and the folder


def load_atlas(path) -> Atlas:
    """Read an atlas written by `sweep` / `Atlas.to_netcdf`."""
    from scipy.io import netcdf_file

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"atlas file {path} does not exist")
    with netcdf_file(path, "r", mmap=False) as f:
        # netcdf_file exposes the global attributes as attributes of the file object
        attrs = {
            k: getattr(f, k, None) for k in ("jaxwater_key", "jaxwater_test", "jaxwater_fixed")
        }
        if any(v is None for v in attrs.values()):
            raise ValueError(f"{path}: not a jaxwater atlas (no jaxwater_key attribute)")
        dec = lambda b: b.decode() if isinstance(b, bytes) else b
        dims = f.variables[MEASURES[0]].dimensions
        axes = {d: np.array(f.variables[d][:], float) for d in dims}
        data = {}
        for k in MEASURES:
            a = np.array(f.variables[k][:])
            data[k] = a.astype(np.int8) if k in ("stable", "never_settles") else a
        return Atlas(
            axes,
            data,
            json.loads(dec(attrs["jaxwater_fixed"])),
            _untuple(json.loads(dec(attrs["jaxwater_test"]))),
            dec(attrs["jaxwater_key"]),
        )


def _untuple(d: dict) -> dict:
    return {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}


# ------------------------------------------------------------------------------ the run


@functools.lru_cache(maxsize=16)
def _point_fn(test, n_steps: int, waves: bool, every: int):
    """The vmapped measure of rows (B, 7) = (spring, damping, force_offset, mass,
    wave_speed, dt, update stable): the fit's rollout and exact metrics, the Figure 5
    study's surface measures."""
    import jax
    import jax.numpy as jnp

    from .. import experiments
    from .._water import _params_from
    from ._curve_metrics import exact_metrics
    from ._settling import _pool_scene, probe_curve
    from ._solve import unsettled

    mesh = _pool_scene(test).mesh if test.kind == "pool" else test.mesh()
    tri, rest = np.asarray(mesh.triangles), np.asarray(mesh.rest)

    def record(disp):
        return experiments.surface_measures(
            tri, rest.astype(disp.dtype), mesh.spacing, mesh.shape, disp, jnp
        )

    def one(row):
        s, c, o, m, w, h = (row[i] for i in range(6))
        params = _params_from(s, c, o, h, w if waves else None)
        t, y, (flipped, slope, rough) = probe_curve(
            test, params, None, n_steps, checked=False, mass=m, record=record, record_every=every
        )
        mask = t <= test.duration + 0.5 * h
        met = exact_metrics(t, y, mask)
        finite = jnp.all(jnp.isfinite(y)) & jnp.all(jnp.isfinite(rough))
        stable = finite & (row[6] > 0)
        nan = jnp.asarray(jnp.nan, y.dtype)
        out = {k: jnp.where(stable, met[k], nan) for k in METRICS}
        out["max_flipped"] = jnp.where(stable, jnp.max(flipped), -1).astype(jnp.int32)
        out["steepest_slope"] = jnp.where(stable, jnp.max(slope), nan)
        out["roughness"] = jnp.where(stable, jnp.max(rough), nan)
        out["stable"] = stable.astype(jnp.int8)
        out["never_settles"] = (unsettled(met["settling_time"], test.duration) | ~stable).astype(
            jnp.int8
        )
        return out

    return jax.vmap(one)


@functools.lru_cache(maxsize=16)
def _compiled(test, n_steps: int, waves: bool, every: int):
    """(jitted point function, the rows' sharding, device count): the batch axis on a
    `Mesh` of every device JAX sees, split by `NamedSharding` (kept between sweeps)."""
    import jax
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    mesh = Mesh(np.array(jax.devices()), ("batch",))
    in_sharding = NamedSharding(mesh, PartitionSpec("batch", None))
    fn = jax.jit(
        _point_fn(test, n_steps, waves, every),
        in_shardings=in_sharding,
        out_shardings=NamedSharding(mesh, PartitionSpec("batch")),
    )
    return fn, in_sharding, mesh.devices.size


def _rows(axes: dict[str, np.ndarray], fixed: dict[str, float], flat: np.ndarray) -> np.ndarray:
    """(len(flat), 7) rows of the points with these flat indices: the 6 parameters and
    whether the update is stable (1.0) by `jaxwater.largest_stable_dt` (the one rule)."""
    from .._water import largest_stable_dt

    shape = tuple(len(a) for a in axes.values())
    idx = np.unravel_index(flat, shape)
    cols = {k: np.full(len(flat), float(fixed[k])) for k in fixed if k in AXES or k == "dt"}
    for (k, a), i in zip(axes.items(), idx):
        cols[k] = a[i]
    order = AXES + ("dt",)
    out = np.stack([cols[k] for k in order] + [np.zeros(len(flat))], axis=-1)
    spacing = float(fixed["_spacing"])
    for j, r in enumerate(out):
        lim = largest_stable_dt(r[0], r[1], r[4], spacing)
        out[j, 6] = float(r[5] < lim)
    return out


def _sweep_key(test, axes, fixed, n_steps) -> str:
    blob = json.dumps(
        {
            "format": _FORMAT,
            "test": {k: repr(v) for k, v in _test_dict(test).items()},
            "axes": {k: a.tolist() for k, a in axes.items()},
            "fixed": fixed,
            "n_steps": n_steps,
            "dtype": str(_float_dtype()),
        },
        sort_keys=True,
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:32]


def _float_dtype():
    from .._mesh import float_dtype

    return np.dtype(float_dtype())


def _chunk_path(parts: Path, i: int) -> Path:
    return parts / f"chunk_{i:07d}.npz"


def _read_chunk(path: Path, key: str, n: int) -> dict[str, np.ndarray] | None:
    """A finished chunk's measures, or None if the file is missing, unreadable, of another
    sweep or incomplete (it is then recomputed)."""
    if not path.is_file():
        return None
    try:
        with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as z:
            if str(z["key"]) != key:
                return None
            out = {k: np.array(z[k]) for k in MEASURES}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
        return None
    if any(v.shape != (n,) for v in out.values()):
        return None
    return out


def _write_chunk(path: Path, key: str, res: dict[str, np.ndarray]) -> None:
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, key=np.array(key), **res)  # atomic_path fsyncs it


def _gather(x) -> np.ndarray:
    import jax

    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        return np.asarray(multihost_utils.process_allgather(x, tiled=True))
    return np.asarray(x)


def _check_args(test, grid, fixed, chunk, surface_every):
    """Check everything a sweep is given, before any work: (axes, fixed, surface_every)."""
    axes = grid_axes(grid)
    fixed_in = dict(fixed or {})
    for k, v in fixed_in.items():
        if k not in _RANGE:
            raise ValueError(f"fixed {k}: not a parameter; allowed: {', '.join(AXES + ('dt',))}")
        if k in axes:
            raise ValueError(f"fixed {k}: {k} is swept by the grid; give it in one place")
        _checked_value(k, v, f"fixed {k}")
    if isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 1:
        raise ValueError(f"chunk must be an integer >= 1 (points per chunk); got {chunk!r}")
    every = (1 if test.kind == "pool" else 5) if surface_every is None else surface_every
    if isinstance(every, bool) or not isinstance(every, int) or every < 1:
        raise ValueError(f"surface_every must be an integer >= 1 (steps); got {every!r}")
    if test.kind == "pool" and every != 1:
        raise ValueError("surface_every: a pool test measures its surface every step (1)")
    return axes, fixed_in, every


@dataclasses.dataclass(frozen=True)
class SweepSpec:
    """A sweep read from TOML (`load_sweep`): what `sweep` takes."""

    name: str
    test: Any
    grid: dict[str, Any]
    fixed: dict[str, float]
    out: Path
    chunk: int
    surface_every: int | None
    path: Path | None = None

    def run(self, progress: bool = True, **kw) -> Atlas:
        """`sweep` with these settings (``kw`` override them: out, chunk)."""
        args = {"fixed": self.fixed, "out": self.out, "chunk": self.chunk}
        args.update(surface_every=self.surface_every, **kw)
        return sweep(self.test, self.grid, progress=progress, **args)


_SWEEP_TOP = {"name", "description", "out", "chunk", "surface_every", "test", "grid", "fixed"}


def load_sweep(path) -> SweepSpec:
    """Read and check a sweep TOML file (example: ``fitting/atlas_paper_pool.toml``).

    Top-level keys: name, description, out (the ``.nc`` file, relative to the TOML; default
    NAME.nc beside it), chunk, surface_every; tables [test] (as a target's), [grid] (see
    `grid_axes`) and [fixed]. Every bad value raises ValueError naming the file and key.
    """
    import tomllib

    from ._targets import _where, settling_test_from_table

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"sweep file {path} does not exist")
    text = path.read_text(encoding="utf-8")
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"{path}: not valid TOML: {e}") from None
    for k in raw:
        if k not in _SWEEP_TOP:
            raise ValueError(
                f"{_where(path, None, k, text)}: unknown key; allowed at the top: "
                f"{', '.join(sorted(_SWEEP_TOP))}"
            )
    for sec in ("test", "grid"):
        if not isinstance(raw.get(sec), dict):
            raise ValueError(f"{_where(path, None, None, text)}: missing table [{sec}]")
    test = settling_test_from_table(raw["test"], path, text)
    name = raw.get("name", path.stem)
    if not isinstance(name, str) or not name:
        raise ValueError(f"{_where(path, None, 'name', text)}: must be a non-empty string")
    out = raw.get("out", f"{name}.nc")
    if not isinstance(out, str) or not out.endswith(".nc"):
        raise ValueError(f"{_where(path, None, 'out', text)}: must be a path ending in .nc")
    fixed = raw.get("fixed", {})
    if not isinstance(fixed, dict):
        raise ValueError(f"{_where(path, None, 'fixed', text)}: must be a table [fixed]")
    chunk = raw.get("chunk", 256)
    every = raw.get("surface_every")
    try:
        _check_args(test, raw["grid"], fixed, chunk, every)
    except ValueError as e:
        raise ValueError(f"{path}: {e}") from None
    return SweepSpec(name, test, raw["grid"], fixed, path.parent / out, chunk, every, path)


def sweep(
    test,
    grid: dict[str, Any],
    *,
    fixed: dict[str, float] | None = None,
    out=None,
    chunk: int = 256,
    surface_every: int | None = None,
    progress: bool = True,
) -> Atlas:
    """Run a settling test at every point of a parameter grid; the look atlas.

    Args:
        test: a `SettlingTest` (or a dict of its fields).
        grid: {parameter: axis} over any of `AXES` (see `grid_axes`): a list of values,
            ``{"lin": [lo, hi, n]}``, ``{"log": [lo, hi, n]}`` or
            ``{"range": [start, stop, step]}``. The grid is their outer product.
        fixed: values of the parameters not swept (spring, damping, force_offset, mass,
            wave_speed, dt); defaults: the fit's (spring 20, damping 5, force_offset 1,
            wave_speed 0, dt 0.02) and the test's mass.
        out: a ``.nc`` path: chunks go to ``OUT.parts/`` as they finish (a stopped sweep
            resumes there) and the atlas to ``out``, atomically. None: in memory only.
        chunk: points per chunk (rounded up to a multiple of the device count); bounds the
            memory: one chunk's rollouts run at a time.
        surface_every: measure the surface (flipped triangles, slope, roughness) after
            every this many steps; default 5 (every 0.1 s at dt 0.02: the surface measures
            cost several water steps each), 1 for a ``pool`` test (its scene records every
            step). The metrics always use every step of the curve.
        progress: a tqdm bar over the points.

    Returns:
        The `Atlas`. Unstable points (the update's limit, or a rollout that leaves the
        finite numbers) have ``stable`` 0, nan metrics and ``max_flipped`` -1.
    """
    import jax
    from tqdm.auto import tqdm

    from ._settling import SettlingTest

    if isinstance(test, dict):
        test = SettlingTest(**test)
    if not isinstance(test, SettlingTest):
        raise TypeError(f"test must be a SettlingTest or a dict of its fields; got {test!r}")
    axes, fixed_in, every = _check_args(test, grid, fixed, chunk, surface_every)
    fx = {**DEFAULTS, "mass": float(test.mass), **{k: float(v) for k, v in fixed_in.items()}}
    for k in axes:
        fx.pop(k, None)
    dt = fx["dt"]
    n_steps = test.n_steps(dt)
    waves = "wave_speed" in axes or fx.get("wave_speed", 0.0) > 0
    spacing = test.spacing
    key = _sweep_key(test, axes, {**fx, "waves": waves, "surface_every": every}, n_steps)
    out = None if out is None else Path(out)

    fn, in_sharding, n_dev = _compiled(test, n_steps, waves, every)
    per = int(math.ceil(chunk / n_dev) * n_dev)
    shape = tuple(len(a) for a in axes.values())
    n = math.prod(shape)
    n_chunks = int(math.ceil(n / per))
    ft = _float_dtype()
    results = {
        k: np.empty(n, np.int32 if k == "max_flipped" else np.int8 if k in _FLAGS else ft)
        for k in MEASURES
    }
    parts = None if out is None else out.with_name(out.name + ".parts")
    writer = jax.process_index() == 0
    done = np.zeros(n_chunks, bool)
    if parts is not None:
        for i in range(n_chunks):
            m = min(per, n - i * per)
            got = _read_chunk(_chunk_path(parts, i), key, m)
            if got is not None:
                done[i] = True
                for k in MEASURES:
                    results[k][i * per : i * per + m] = got[k]
        if jax.process_count() > 1:  # every host runs the chunks process 0 has not found
            from jax.experimental import multihost_utils

            done = np.asarray(multihost_utils.broadcast_one_to_all(done)).astype(bool)
        if writer:
            parts.mkdir(parents=True, exist_ok=True)
    fx_rows = {**fx, "_spacing": spacing}
    evaluated = 0
    with tqdm(total=n, desc=f"sweep {test.kind}", unit="pt", disable=not progress) as bar:
        bar.update(int(sum(min(per, n - i * per) for i in np.flatnonzero(done))))
        for i in np.flatnonzero(~done):
            lo, m = i * per, min(per, n - i * per)
            flat = np.arange(lo, lo + per) % n  # the last chunk padded with repeated points
            rows = _rows(axes, fx_rows, flat).astype(ft)
            # Every process builds the same rows and hands each of its devices its slice.
            arr = jax.make_array_from_callback(rows.shape, in_sharding, lambda ix, r=rows: r[ix])
            res = {k: _gather(v)[:m] for k, v in fn(arr).items()}
            evaluated += m
            for k in MEASURES:
                results[k][lo : lo + m] = res[k]
            if parts is not None and writer:
                _write_chunk(_chunk_path(parts, i), key, res)
            bar.update(m)
    atlas = Atlas(
        axes,
        {k: v.reshape(shape) for k, v in results.items()},
        {k: float(v) for k, v in fx.items()},
        _test_dict(test),
        key,
    )
    if out is not None and writer:
        atlas.to_netcdf(out)
    sweep.last_evaluated = evaluated  # points run by the last call (the rest were resumed)
    return atlas


_FLAGS = ("stable", "never_settles")
sweep.last_evaluated = 0
