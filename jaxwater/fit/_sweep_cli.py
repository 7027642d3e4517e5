"""`jaxwater sweep SWEEP.toml [--out A.nc] [--plot P.png]`: a look atlas from the shell.

Part of `jaxwater.fit`; registered in `jaxwater.cli.COMMANDS`. Every argument and the whole
TOML file are checked before any rollout runs; imports stay light until the command runs.
"""

from __future__ import annotations

from pathlib import Path


def register(parser) -> None:
    parser.add_argument("sweep", metavar="SWEEP.toml", help="the sweep (test, grid, fixed)")
    parser.add_argument("--out", help="the atlas file (.nc); default: the TOML's out")
    parser.add_argument("--chunk", type=int, help="points per chunk (default: the TOML's)")
    parser.add_argument("--plot", help="also write the atlas maps as PNG")
    parser.add_argument(
        "--x", default=None, help="parameter across the maps (default: the grid's first)"
    )
    parser.add_argument(
        "--y", default=None, help="parameter up the maps (default: the grid's second)"
    )
    parser.add_argument("--no-cache", action="store_true", help="no persistent JAX cache")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def main(args) -> int:
    from . import _cache, _sweep

    spec = _sweep.load_sweep(args.sweep)
    kw = {}
    if args.out is not None:
        if not args.out.endswith(".nc"):
            raise ValueError(f"--out must be a path ending in .nc; got {args.out!r}")
        kw["out"] = Path(args.out)
    if args.chunk is not None:
        if args.chunk < 1:
            raise ValueError(f"--chunk must be >= 1 (points per chunk); got {args.chunk}")
        kw["chunk"] = args.chunk
    names = list(_sweep.grid_axes(spec.grid))
    x = args.x or names[0]
    y = args.y or (names[1] if len(names) > 1 else None)
    if args.plot is not None:
        if not args.plot.endswith(".png"):
            raise ValueError(f"--plot must be a path ending in .png; got {args.plot!r}")
        for flag, v in (("--x", x), ("--y", y)):
            if v not in names:
                raise ValueError(
                    f"{flag}: the maps need two swept parameters of {args.sweep} "
                    f"(swept: {', '.join(names)}); got {v!r}"
                )
        if x == y:
            raise ValueError("--x and --y must name two different parameters")
    if not args.no_cache:
        _cache.enable_compilation_cache()
    atlas = spec.run(progress=not args.quiet, **kw)
    out = kw.get("out", spec.out)
    ok = atlas.data["stable"] == 1
    settles = ok & (atlas.data["never_settles"] == 0)
    print(
        f"atlas {spec.name}: {ok.size} points over {' x '.join(names)}; "
        f"{int(ok.sum())} stable, {int(settles.sum())} settle; written to {out}"
    )
    if args.plot is not None:
        from ._atlas_plot import plot_atlas

        plot_atlas(atlas, args.plot, x=x, y=y)
        print(f"  maps: {args.plot}")
    return 0
