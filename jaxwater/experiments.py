"""The paper's six experiments: spring {20, 40, 10} x {small body m = 1, large body m = 2}.

Each experiment is the paper pool (`scene.paper_pool`,
paper push mode, waves off so that the body can come to rest and the numbers are about the
deformation alone) with one pink body and the purple player, and the same scripted,
deterministic player path: wait, push the body across the pool (+z) at full speed, keep
pushing slowly, stop, back off, and leave the body to settle. Measured under the pushed body
(the depth of the water surface below its centre, or the deepest of its three push points
for the large capsule): peak depth, steady sag at rest, settling time after the push ends,
the largest count of flipped (inverted) triangles, the steepest slope, and the body's path.

``jaxwater experiments [--out DIR]`` prints the table and writes ``experiments.json``,
``experiments.csv`` and ``experiments.png`` (atomically, as one set).

What the rule causes (measured; tests/test_experiments.py holds each claim). The paper's
project re-casts the push point on the deformed surface every step (hit point + hit normal *
offset), so the vertex under a resting body sees |d| = offset and receives F_w / (1 +
offset^2) along the hit triangle's face normal: the resting sag is F_w cos(theta) / (F_s (1 +
offset^2)), theta the tilt of that face, which is the linear F_w / (F_s (1 + offset^2))
while the dent is shallow (tests/test_pipeline.py measures where each form holds: the linear
one to F_w / F_s ~ 0.6, the tilted one to ~1.5, no resting state from ~2).

Why the breakdown sits near F_w ~ F_s, as the paper says: with offset 1 the dent under a
resting body is F_w / (2 F_s) deep and, by Eq. 1's 1 / (1 + d^2), about one offset wide.
At F_w ~ F_s it is half as deep as it is wide; the faces under the body tilt, the push they
carry turns sideways, and from F_w ~ 2 F_s (the large body's 19.6 N per ray at spring 10 is
1.96 F_s) a deeper dent buys no more support than it costs: no resting state follows.

What the paper saw at spring 10 ("inverts itself ... an agitated or stormy sea") is, on the
faithful rule, a stormy surface without inversion: with the large body the surface is about
6 times rougher than at spring 20 (RMS discrete Laplacian of the heights), its slopes reach
70 degrees, the body bobs by 0.4 units over the last 2 s and is not at rest when the run
ends; no triangle flips. (That run is chaotic: its late seconds follow the last bits of
rounding, which differ between processors, so whether the depth under the body ends inside
the 2 % settling band is not a property of the physics: never here, from 6.3 s of the 9.1 s
with XLA's SSE4.2 code.) Triangles flip only softer: at spring 5 with the large body. `inversion_study` runs
every mechanism of the Unity project that could invert the mesh (face vs interpolated
normals, the deformer and the player's forces at 300 fps, the impact push once or every time,
pushes while airborne, bodies falling through); none flips a triangle at spring 10, so the
paper preset keeps Unity's own combination (face normals, one frame per physics step, the
impact on every new contact, airborne pushes, no falling through).

In these runs the bodies are still moving when they are measured: with Unity's drag 0 a
pushed body rolls on across the pool to the far wall, so "steady sag" is the mean depth
over the last 5 % of the run, not a resting sag, and the table says "never" where the depth
under the body does not stay in its 2 % band.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from . import metrics
from ._collider import raycast_down
from ._io import atomic_path, output_set, write_json, write_text
from .scene import Controls, Scene, body_arrays, paper_pool, simulate, water_vertices

__all__ = [
    "EXPERIMENTS",
    "ExperimentResult",
    "experiment_frames",
    "experiment_scene",
    "format_table",
    "player_path",
    "run_all",
    "run_experiment",
    "surface_measures",
]

EXPERIMENTS: tuple[str, ...] = (
    "spring20_small",
    "spring20_large",
    "spring40_small",
    "spring40_large",
    "spring10_small",
    "spring10_large",
)
DT = 0.02
# The scripted player path: (direction (x, z), seconds). Speeds are fractions of 10.
SETTLE_S, FAST_S, SLOW_S, BACK_S, REST_S = 1.0, 0.5, 1.2, 0.4, 6.0
PUSH_END_S = SETTLE_S + FAST_S + SLOW_S  # the push ends here; settling is measured from it
BOB_S = 2.0  # the body's bob: the range of its height over the run's last seconds


def _parse(name: str) -> tuple[float, str]:
    if name not in EXPERIMENTS:
        raise ValueError(f"unknown experiment {name!r}; choose from {', '.join(EXPERIMENTS)}")
    spring, body = name.split("_")
    return float(spring.removeprefix("spring")), body


def player_path() -> Controls:
    """The scripted player path shared by all six experiments (one row per 0.02 s step)."""
    return Controls.segments(
        [
            ((0.0, 0.0), SETTLE_S),  # let both bodies land and settle
            ((0.0, 1.0), FAST_S),  # run at the body at the paper's speed 10
            ((0.0, 0.3), SLOW_S),  # keep pushing it across the pool at speed 3
            ((0.0, -1.0), BACK_S),  # back off
            ((0.0, 0.0), REST_S),  # leave the body to come to rest
        ],
        dt=DT,
    )


def experiment_scene(
    name: str, push_mode: str = "paper", waves: bool = False, spring=None, **scene_kw
) -> Scene:
    """The scene of one experiment: the paper pool with the named spring and body.

    ``spring`` overrides the name's spring; ``scene_kw`` go to `scene.paper_pool` (the
    study's switches: push_normal, frame_rate, impact_push, push_airborne, fall_through)."""
    named, body = _parse(name)
    spring = named if spring is None else float(spring)
    if body == "small":
        pos = (0.0, 0.5, -6.5)
    else:
        pos = (0.0, 1.5, -5.5)
    return paper_pool(
        spring=spring,
        damping=5.0,
        body=body,
        waves=waves,
        push_mode=push_mode,
        player_position=(0.0, 0.5, -9.0),
        body_position=pos,
        **scene_kw,
    )


@dataclasses.dataclass
class ExperimentResult:
    """Metrics and curves of one experiment.

    Attributes:
        name, spring, body ("small" | "large"), mass (kg), push_mode.
        t: (T,) seconds. depth: (T,) depth of the surface under the pushed body (units,
        positive = down). flipped: (T,) flipped triangles. slope: (T,) steepest slope (deg).
        path: (T, 3) the pushed body's centre. player: (T, 3) the player's centre.
        metrics: peak_depth, steady_sag, predicted_sag (superposed Eq. 1 at rest),
        settling_time (s after the push ends; nan if never), max_flipped, steepest_slope,
        path_length, final_position, in_pool.
    """

    name: str
    spring: float
    body: str
    mass: float
    push_mode: str
    t: np.ndarray
    depth: np.ndarray
    flipped: np.ndarray
    slope: np.ndarray
    path: np.ndarray
    player: np.ndarray
    metrics: dict

    def row(self) -> dict:
        """The table/CSV row: name, spring, body, mass and the scalar metrics."""
        m = self.metrics
        return {
            "name": self.name,
            "spring": self.spring,
            "body": self.body,
            "mass": self.mass,
            "weight_N": round(self.mass * 9.81, 4),
            "peak_depth": m["peak_depth"],
            "steady_sag": m["steady_sag"],
            "predicted_sag": m["predicted_sag"],
            "settling_time_s": m["settling_time"],
            "max_flipped": m["max_flipped"],
            "steepest_slope_deg": m["steepest_slope"],
            "roughness": m["roughness"],
            "bob": m["bob"],
            "path_length": m["path_length"],
            "final_x": m["final_position"][0],
            "final_z": m["final_position"][2],
            "in_pool": m["in_pool"],
        }

    def to_json(self, path_every: int = 5) -> dict:
        """A JSON-ready dict: the row, and the body path every ``path_every`` steps."""
        d = self.row()
        d["push_mode"] = self.push_mode
        d["path_t"] = [round(float(x), 4) for x in self.t[::path_every]]
        d["path"] = np.round(self.path[::path_every], 4).tolist()
        return d


def _predicted_sag(scene: Scene, body_index: int) -> float:
    """Resting depth of the vertex under the body by Eq. 1 with the push point re-cast each
    step (|d| = offset for its own point), superposed over the body's push points at
    horizontal offsets dx_k (only the vertical part of each push deepens it):
    sum_k F / (spring (1 + offset^2 + dx_k^2)) * offset / sqrt(offset^2 + dx_k^2)."""
    bd = scene.bodies
    f = float(bd.mass[body_index]) * float(scene.gravity)
    o = float(scene.params.force_offset)
    s = float(scene.params.spring)
    offs = [dx for (i, dx) in bd.push_slots if i == body_index]
    return sum(f / (s * (1.0 + o * o + dx * dx)) * o / math.hypot(o, dx) for dx in offs)


@eqx.filter_jit
def _depth_frames(mesh, water, xs, zs, window):
    """(T,) deepest rest + displacement surface depth under the points (T, K) of each frame:
    exact downward ray casts from above (0 where a ray meets no water)."""

    def one(disp, x, z):
        hit = raycast_down(mesh, mesh.rest + disp, x, z, jnp.full_like(x, 1e6), window=window)
        return jnp.max(jnp.where(hit.hit, -hit.point[:, 1], 0.0))

    return jax.vmap(one)(water, xs, zs)


def _depth_under(scene: Scene, water: np.ndarray, pos: np.ndarray, body_index: int):
    """(T,) depth of the rest+displacement surface under the body's push points (deepest)."""
    offs = np.array([dx for (i, dx) in scene.bodies.push_slots if i == body_index])
    xs = pos[:, body_index, 0][:, None] + offs[None, :]
    zs = np.broadcast_to(pos[:, body_index, 2][:, None], xs.shape)
    ft = scene.mesh.rest.dtype
    return np.asarray(
        _depth_frames(
            scene.mesh,
            jnp.asarray(water, ft),
            jnp.asarray(xs, ft),
            jnp.asarray(zs, ft),
            scene.collider_window,
        ),
        dtype=float,
    )


def surface_measures(triangles, rest, spacing, shape, water, xp=np):
    """Flipped triangles, steepest slope and roughness of rest + displacement frames.

    The Figure 5 study's measures of the surface, written once over an array namespace:
    NumPy here, `jax.numpy` inside a sweep's compiled rollout.

    Args:
        triangles: (T, 3) vertex indices. rest: (V, 3) rest positions. spacing: grid
            spacing (world units). shape: (nx, nz) vertices of the grid.
        water: (..., V, 3) displacements (any leading axes: frames).
        xp: the array namespace (``numpy`` or ``jax.numpy``).

    Returns:
        (flipped, slope, roughness), each of shape (...): triangles whose normal has y <= 0
        (inverted), the steepest face slope (degrees), and the RMS of the discrete
        Laplacian of the heights over the grid's interior (1 / world units; 0 for a plane).
    """
    p = rest + water
    a, b, c = (xp.take(p, triangles[:, i], axis=-2) for i in range(3))
    n = xp.cross(b - a, c - a)
    ny = n[..., 1]
    flipped = xp.sum(ny <= 0.0, axis=-1)
    cos = xp.clip(xp.abs(ny) / xp.maximum(xp.linalg.norm(n, axis=-1), 1e-12), 0.0, 1.0)
    slope = xp.degrees(xp.arccos(xp.min(cos, axis=-1)))
    nx, nz = shape
    hgt = water[..., 1].reshape(water.shape[:-2] + (nx, nz))
    lap = (
        hgt[..., 2:, 1:-1]
        + hgt[..., :-2, 1:-1]
        + hgt[..., 1:-1, 2:]
        + hgt[..., 1:-1, :-2]
        - 4.0 * hgt[..., 1:-1, 1:-1]
    ) / (spacing * spacing)
    rough = xp.sqrt(xp.mean(lap * lap, axis=(-2, -1)))
    return flipped, slope, rough


def _surface(scene: Scene, water: np.ndarray):
    """(T,) flipped triangles, steepest slope (degrees) and roughness (RMS discrete Laplacian
    of the heights, 1 / world units) of each rest + displacement frame."""
    m = scene.mesh
    return surface_measures(
        np.asarray(m.triangles), np.asarray(m.rest), m.spacing, m.shape, water, np
    )


def run_experiment(
    name: str, *, push_mode: str = "paper", waves: bool = False, spring=None, **scene_kw
) -> ExperimentResult:
    """Run one of `EXPERIMENTS` and measure it (deterministic: same numbers every run).

    Args:
        name: e.g. "spring20_small".
        push_mode: "paper" (the paper's Eq. 2 rule) or "contact".
        waves: add the paper's waves (the body then never comes fully to rest).
        spring, **scene_kw: as for `experiment_scene` (the inversion study's switches).
    """
    _, body = _parse(name)
    scene = experiment_scene(name, push_mode, waves, spring, **scene_kw)
    spring = float(scene.params.spring)
    controls = player_path()
    final, traj = simulate(scene, controls, record="state")
    del final
    t = DT * np.arange(1, controls.n_steps + 1)
    water = np.asarray(traj.water.displacement, dtype=np.float64)
    pos = np.asarray(traj.bodies.position, dtype=np.float64)
    k = 1  # the pushed body (0 is the player)
    depth = _depth_under(scene, water, pos, k)
    flipped, slope, rough = _surface(scene, water)  # every frame, once
    flipped = flipped.astype(int)
    after = t >= PUSH_END_S - 1e-9
    ta, da = t[after], depth[after]
    x0, x1, z0, z1 = scene.bounds
    last = pos[-1, k]
    steps = np.linalg.norm(np.diff(pos[:, k], axis=0), axis=-1)
    bob_from = t >= t[-1] - BOB_S + 1e-9
    m = {
        "peak_depth": float(np.max(depth)),
        "roughness": float(np.max(rough)),
        "bob": float(np.ptp(pos[bob_from, k, 1])),
        "steady_sag": metrics.steady_sag(ta, da),
        "predicted_sag": _predicted_sag(scene, k),
        "settling_time": metrics.settling_time(ta, da),
        "max_flipped": int(np.max(flipped)),
        "steepest_slope": float(np.max(slope)),
        "path_length": float(np.sum(steps)),
        "final_position": [float(v) for v in last],
        "in_pool": bool(x0 <= last[0] <= x1 and z0 <= last[2] <= z1),
    }
    return ExperimentResult(
        name=name,
        spring=spring,
        body=body,
        mass=float(scene.bodies.mass[k]),
        push_mode=push_mode,
        t=t,
        depth=depth,
        flipped=flipped,
        slope=slope,
        path=pos[:, k],
        player=pos[:, 0],
        metrics=m,
    )


def run_all(names=None, *, push_mode: str = "paper", progress: bool = True, waves: bool = False):
    """Run several experiments (default: all six, in `EXPERIMENTS` order); list of results."""
    names = list(EXPERIMENTS if names is None else names)
    for n in names:
        _parse(n)
    if progress:
        from tqdm import tqdm

        it = tqdm(names, desc="experiments", unit="exp")
    else:
        it = names
    return [run_experiment(n, push_mode=push_mode, waves=waves) for n in it]


def experiment_frames(name: str, times, *, push_mode: str = "paper", waves: bool = False):
    """Frames of one experiment for a renderer (Figures 3-5).

    Args:
        name: one of `EXPERIMENTS`.
        times: seconds (each in (0, duration]); each picks the step at or before it.

    Returns:
        list of (water_vertices (V, 3) without waves, body_arrays dict, t seconds).
    """
    scene = experiment_scene(name, push_mode, waves)
    controls = player_path()
    duration = controls.n_steps * DT
    times = [float(x) for x in np.atleast_1d(np.asarray(times, dtype=float))]
    for x in times:
        if not (math.isfinite(x) and 0.0 < x <= duration + 1e-9):
            raise ValueError(f"times must be in (0, {duration:g}] seconds; got {x}")
    _, traj = simulate(scene, controls, record="state")
    out = []
    for x in times:
        i = min(int(math.floor(x / DT + 1e-6)) - 1, controls.n_steps - 1)
        i = max(i, 0)
        st = jax.tree_util.tree_map(lambda arr, i=i: arr[i], traj)
        out.append((water_vertices(scene, st), body_arrays(scene, st), float(traj.t[i])))
    return out


def format_table(results) -> str:
    """The results as a markdown table."""
    hdr = (
        "| experiment | spring | body | m g (N) | peak depth | steady sag | predicted sag "
        "| settle (s) | max flipped | steepest (deg) | roughness | bob | path | in pool |"
    )
    lines = [hdr, "|" + "---|" * 14]
    for r in results:
        w = r.row()
        st = "never" if math.isnan(w["settling_time_s"]) else f"{w['settling_time_s']:.2f}"
        lines.append(
            f"| {w['name']} | {w['spring']:g} | {w['body']} | {w['weight_N']:.2f} "
            f"| {w['peak_depth']:.3f} | {w['steady_sag']:.3f} | {w['predicted_sag']:.3f} "
            f"| {st} | {w['max_flipped']} | {w['steepest_slope_deg']:.1f} "
            f"| {w['roughness']:.2f} | {w['bob']:.3f} "
            f"| {w['path_length']:.2f} | {'yes' if w['in_pool'] else 'no'} |"
        )
    return "\n".join(lines)


def write_results(results, out: Path) -> dict[str, Path]:
    """Write experiments.json, experiments.csv and experiments.png into ``out`` as one set
    (`jaxwater._io.output_set`: after a kill the three are all old or all new)."""
    out = Path(out)
    buf = io.StringIO()
    rows = [r.row() for r in results]
    wr = csv.DictWriter(buf, fieldnames=list(rows[0]))
    wr.writeheader()
    wr.writerows(rows)
    with output_set(out) as s:
        paths = {
            "json": write_json(s.path("experiments.json"), [r.to_json() for r in results]),
            "csv": write_text(s.path("experiments.csv"), buf.getvalue()),
            "png": _plot(results, s.path("experiments.png")),
        }
    return {k: s.final(p) for k, p in paths.items()}


def _plot(results, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2), dpi=100)
    colours = {20.0: "tab:blue", 40.0: "tab:green", 10.0: "tab:red"}
    for r in results:
        ls = "-" if r.body == "large" else "--"
        c = colours.get(r.spring, "k")
        axes[0].plot(r.t, r.depth, ls, color=c, label=f"{r.name}")
        axes[1].plot(r.t, r.flipped, ls, color=c, label=f"{r.name}")
        axes[2].plot(r.path[:, 2], r.path[:, 0], ls, color=c, label=f"{r.name}")
    for ax in axes[:2]:
        ax.axvline(PUSH_END_S, color="0.5", lw=0.8, ls=":")
    axes[0].set(
        xlabel="time (s)",
        ylabel="depth under the body (units)",
        title="Depth under the pushed body",
    )
    axes[0].invert_yaxis()
    axes[1].set(xlabel="time (s)", ylabel="flipped triangles", title="Inverted triangles")
    axes[2].set(
        xlabel="z (units)", ylabel="x (units)", title="Body path (top view)", xlim=(-10, 10)
    )
    axes[0].legend(fontsize=7)
    fig.suptitle("The paper's six experiments (dotted line: the push ends)")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp)
    plt.close(fig)
    return Path(path)


# ----------------------------------------------------------------------------- CLI, demo


def register(parser) -> None:
    parser.add_argument("--out", default="out/experiments", help="output folder")
    parser.add_argument("--mode", default="paper", choices=["paper", "contact"], help="push mode")
    parser.add_argument("--waves", action="store_true", help="add the paper's waves")
    parser.add_argument(
        "--only", action="append", default=None, metavar="NAME", help="run only these (repeat)"
    )
    parser.add_argument(
        "--study",
        action="store_true",
        help="run the inversion study (every mechanism x springs 40, 20, 10, 5) instead",
    )


def main(args) -> int:
    from ._io import check_out_dir

    check_out_dir(args.out, "--out")
    for name in args.only or ():
        if name not in EXPERIMENTS:
            raise ValueError(
                f"--only: unknown experiment {name!r}; choose from {', '.join(EXPERIMENTS)}"
            )
    if args.study:
        rows = inversion_study()
        table = format_study(rows)
        print(table)
        with output_set(Path(args.out)) as s:  # the JSON and the table: one set
            written = {
                "json": write_json(s.path("inversion_study.json"), rows),
                "md": write_text(s.path("inversion_study.md"), table + chr(10)),
            }
        for k, p in written.items():
            print(f"{k}: {s.final(p)}")
        return 0
    results = run_all(args.only, push_mode=args.mode, waves=args.waves)
    print(format_table(results))
    paths = write_results(results, Path(args.out))
    for k, p in paths.items():
        print(f"{k}: {p}")
    return 0


def demo(out: Path) -> None:
    """`make demo` step: the six experiments, table printed, JSON/CSV/PNG written."""
    results = run_all()
    print(format_table(results))
    print(findings(results))
    for k, p in write_results(results, Path(out) / "experiments").items():
        print(f"{k}: {p}")


def findings(results) -> str:
    """A few lines on what the run shows of the paper's findings (measured, not claimed)."""
    by = {r.name: r for r in results}
    lines = []
    if {"spring20_small", "spring40_small"} <= set(by):
        a, c = by["spring20_small"], by["spring40_small"]
        lines.append(
            f"small body: spring 40 sags {c.metrics['steady_sag']:.3f} vs "
            f"{a.metrics['steady_sag']:.3f} at spring 20 (ratio "
            f"{c.metrics['steady_sag'] / max(a.metrics['steady_sag'], 1e-12):.2f}; the linear "
            "rule at rest: 0.5)"
        )
    if {"spring10_large", "spring20_large"} <= set(by):
        r, q = by["spring10_large"].metrics, by["spring20_large"].metrics
        settles = "settles" if math.isfinite(r["settling_time"]) else "never settles"
        lines.append(
            f"spring 10, large body: {r['roughness'] / max(q['roughness'], 1e-12):.1f}x as rough "
            f"as spring 20, slopes to {r['steepest_slope']:.0f} deg, bobs {r['bob']:.2f} over "
            f"the last {BOB_S:g} s and {settles}; {r['max_flipped']} flipped triangles "
            f"(the paper's 'stormy sea'; triangles flip only at softer springs, see --study)"
        )
    return "\n".join(lines)


# ----------------------------------------------------------------------------- the study

# Each mechanism by which the paper's Unity project could invert the mesh, as one switch
# changed from the paper preset (`scene.paper_pool`): (label, scene keywords).
MECHANISMS: tuple[tuple[str, dict], ...] = (
    ("paper preset (Unity)", {}),
    ("interpolated normals", {"push_normal": "interpolated"}),
    ("deformer at 300 fps", {"frame_rate": 300.0, "player_per_frame": False}),
    ("deformer and player forces at 300 fps", {"frame_rate": 300.0, "player_per_frame": True}),
    ("impact push on the first contact only", {"impact_push": "first"}),
    ("no pushes while airborne", {"push_airborne": False}),
    ("bodies fall through the mesh", {"fall_through": True}),
)
STUDY_SPRINGS = (40.0, 20.0, 10.0, 5.0)  # the paper's three, and a softer one where it flips
STUDY_WINDOW = 6  # cells: the collider's exact range for every spring of the study


def inversion_study(
    mechanisms=MECHANISMS, springs=STUDY_SPRINGS, bodies=("small", "large"), progress=True
) -> list[dict]:
    """The six experiments (and spring 5) under each mechanism of `MECHANISMS`.

    Returns one row per (mechanism, spring, body): max flipped triangles (normal y <= 0),
    roughness (max RMS discrete Laplacian of the heights), steepest slope (degrees), the
    body's bob over the last 2 s, whether the depth under it settles, and whether it stayed
    in the pool. ``jaxwater experiments --study`` prints the table and writes it."""
    runs = [(lab, kw, s, b) for lab, kw in mechanisms for s in springs for b in bodies]
    it = runs
    if progress:
        from tqdm import tqdm

        it = tqdm(runs, desc="inversion study", unit="run")
    rows = []
    for lab, kw, s, b in it:
        # at spring 5 vertices move up to ~1.5 units sideways: a wider exact ray-cast window
        r = run_experiment(f"spring20_{b}", spring=s, collider_window=STUDY_WINDOW, **kw)
        m = r.metrics
        rows.append(
            {
                "mechanism": lab,
                "spring": s,
                "body": b,
                "max_flipped": m["max_flipped"],
                "roughness": m["roughness"],
                "steepest_slope": m["steepest_slope"],
                "bob": m["bob"],
                "settles": bool(math.isfinite(m["settling_time"])),
                "in_pool": m["in_pool"],
                "peak_depth": m["peak_depth"],
            }
        )
    return rows


def format_study(rows) -> str:
    """The study as a markdown table."""
    out = [
        "| mechanism | spring | body | max flipped | roughness | steepest (deg) | bob (last 2 s) "
        "| settles | in pool |",
        "|---|---:|---|---:|---:|---:|---:|---|---|",
    ]
    for r in rows:
        out.append(
            f"| {r['mechanism']} | {r['spring']:g} | {r['body']} | {r['max_flipped']} | "
            f"{r['roughness']:.2f} | {r['steepest_slope']:.1f} | {r['bob']:.3f} | "
            f"{'yes' if r['settles'] else 'no'} | {'yes' if r['in_pool'] else 'no'} |"
        )
    return "\n".join(out)


def stored_study() -> list[dict]:
    """The inversion study as shipped with the package (``jaxwater experiments --study``
    wrote it; tests check its paper-preset rows against a fresh run)."""
    import json
    from importlib import resources

    return json.loads(resources.files("jaxwater").joinpath("data/inversion_study.json").read_text())
