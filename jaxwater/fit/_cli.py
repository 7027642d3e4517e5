"""`jaxwater fit TARGET.toml [--out R.json] [--plot P.png]`: fit a target look from the shell.

Part of `jaxwater.fit`; registered in `jaxwater.cli.COMMANDS`. Imports stay light until the
command runs (the CLI parser imports every command module).
"""

from __future__ import annotations

import sys
from pathlib import Path


def register(parser) -> None:
    parser.add_argument("targets", nargs="+", metavar="TARGET.toml", help="target look(s)")
    parser.add_argument(
        "--out",
        help="result JSON (default: beside the target, TARGET.json); one target only. "
        "A failed fit writes R.failed.json instead and leaves R.json as it was",
    )
    parser.add_argument(
        "--plot",
        help="write the curve + landscape plot as PNG (one target); for a look given as "
        "frames, the per-frame SSIM plot (default TARGET.ssim.png, beside TARGET.montage.png)",
    )
    parser.add_argument(
        "--start",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="start value of a free parameter (repeat for each); default: closed-form start",
    )
    parser.add_argument(
        "--data",
        action="append",
        default=[],
        metavar="DIR",
        help="a folder the targets' curve files may also come from (repeat for more); a "
        "curve is otherwise read only from inside its target's folder",
    )
    parser.add_argument("--no-cache", action="store_true", help="no persistent JAX cache")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")


def _parse_start(items: list[str]) -> dict[str, float] | None:
    import math

    if not items:
        return None
    out = {}
    for it in items:
        name, sep, val = it.partition("=")
        if not sep:
            raise ValueError(f"--start must be NAME=VALUE (e.g. spring=20); got {it!r}")
        try:
            out[name.strip()] = float(val)
        except ValueError:
            raise ValueError(f"--start {name}: {val!r} is not a number") from None
        if not math.isfinite(out[name.strip()]):
            raise ValueError(f"--start {name}: must be finite; got {val!r}")
    return out


def check_start(start: dict[str, float], target, source: str) -> None:
    """Refuse a start value of a parameter that is not free or lies outside its bound, as
    the TOML's ``[start]`` is refused."""
    unknown = set(start) - set(target.free)
    if unknown:
        raise ValueError(
            f"--start {', '.join(sorted(unknown))}: not a free parameter of "
            f"{source} (free: {', '.join(target.free)})"
        )
    for k, x in start.items():
        lo, hi = target.free[k]
        if not lo <= x <= hi:
            raise ValueError(
                f"--start {k}={x:g} is outside the bound [{lo:g}, {hi:g}] of [free] {k} in {source}"
            )


def check_outputs(args) -> list[Path]:
    """The result file of each target (--out or TARGET.json) and --plot, checked writable
    before the fit runs."""
    from .._io import check_out_file

    outs = [Path(args.out) if args.out else Path(p).with_suffix(".json") for p in args.targets]
    for o in outs:
        check_out_file(o, "--out" if args.out else "result file")
        check_out_file(o.with_suffix(".failed.json"), "--out" if args.out else "result file")
    if args.plot:
        check_out_file(args.plot, "--plot")
    return outs


def main(args) -> int:
    from . import _cache, _result, _solve, _targets

    if len(args.targets) > 1 and (args.out or args.plot or args.start):
        raise ValueError("--out, --plot and --start take one target; give one TARGET.toml")
    for d in args.data:
        if not Path(d).is_dir():
            raise NotADirectoryError(f"--data {d} is not a folder")
    targets = [_targets.load_target(p, curve_dirs=args.data) for p in args.targets]
    outs = check_outputs(args)
    from ._frames import FrameTarget

    if any(isinstance(t, FrameTarget) for t in targets):
        if args.start:
            raise ValueError("--start: a look given as frames starts from its coarse search")
        if not args.no_cache:
            _cache.enable_compilation_cache()
        return _main_frames(args, targets)
    start = _parse_start(args.start)
    if start is not None:
        check_start(start, targets[0], str(args.targets[0]))
        start = {**{k: v for k, v in targets[0].start.items()}, **start}
    if not args.no_cache:
        _cache.enable_compilation_cache()
    results = _solve.fit_batch(targets, None if start is None else [start], progress=not args.quiet)
    failed = 0
    for out, r in zip(outs, results):
        written = _result.save_result(r, out)
        print(r.table())
        print(f"  result: {written}" + ("" if r.success else f" ({out} left as it was)"))
        failed += not r.success
    if args.plot:
        results[0].plot(args.plot)
        print(f"  plot: {args.plot}")
    if failed:
        print(f"jaxwater fit: {failed} target(s) not reached", file=sys.stderr)
    return 1 if failed else 0


def _main_frames(args, targets) -> int:
    """Fit each target (frame targets by `fit_frames`); write the JSON, and for a frame
    target its montage and per-frame SSIM plot (all atomic; a failed fit writes
    R.failed.json and no pictures over a previous result's)."""
    from . import _fit_frames, _result, _solve
    from ._frames import FrameTarget

    failed = 0
    for path, tg in zip(args.targets, targets):
        out = Path(args.out) if args.out else Path(path).with_suffix(".json")
        if not isinstance(tg, FrameTarget):
            r = _solve.fit_batch([tg], None, progress=not args.quiet)[0]
            written = _result.save_result(r, out)
            print(r.table())
        else:
            r = _fit_frames.fit_frames(tg, progress=not args.quiet)
            written = _fit_frames.save_frame_result(r, out)
            print(r.table())
            tag = "" if r.success else ".failed"
            montage = out.with_name(f"{out.stem}{tag}.montage.png")
            ssim = out.with_name(f"{out.stem}{tag}.ssim.png")
            if args.plot and len(targets) == 1 and r.success:
                ssim = Path(args.plot)
            r.save_montage(montage)
            r.save_ssim_plot(ssim)
            print(f"  montage: {montage}")
            print(f"  SSIM plot: {ssim}")
        print(f"  result: {written}" + ("" if r.success else f" ({out} left as it was)"))
        failed += not r.success
    if failed:
        print(f"jaxwater fit: {failed} target(s) not reached", file=sys.stderr)
    return 1 if failed else 0
