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
    parser.add_argument("--no-cache", action="store_true", help="no persistent JAX cache")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")


def _parse_start(items: list[str]) -> dict[str, float] | None:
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
    return out


def main(args) -> int:
    from . import _cache, _result, _solve, _targets

    if len(args.targets) > 1 and (args.out or args.plot or args.start):
        raise ValueError("--out, --plot and --start take one target; give one TARGET.toml")
    if not args.no_cache:
        _cache.enable_compilation_cache()
    targets = [_targets.load_target(p) for p in args.targets]
    from ._frames import FrameTarget

    if any(isinstance(t, FrameTarget) for t in targets):
        if args.start:
            raise ValueError("--start: a look given as frames starts from its coarse search")
        return _main_frames(args, targets)
    start = _parse_start(args.start)
    if start is not None:
        unknown = set(start) - set(targets[0].free)
        if unknown:
            raise ValueError(
                f"--start {', '.join(sorted(unknown))}: not a free parameter of "
                f"{args.targets[0]} (free: {', '.join(targets[0].free)})"
            )
        start = {**{k: v for k, v in targets[0].start.items()}, **start}
    results = _solve.fit_batch(targets, None if start is None else [start], progress=not args.quiet)
    failed = 0
    for path, r in zip(args.targets, results):
        out = Path(args.out) if args.out else Path(path).with_suffix(".json")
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
    from . import _look, _result, _solve
    from ._frames import FrameTarget

    failed = 0
    for path, tg in zip(args.targets, targets):
        out = Path(args.out) if args.out else Path(path).with_suffix(".json")
        if not isinstance(tg, FrameTarget):
            r = _solve.fit_batch([tg], None, progress=not args.quiet)[0]
            written = _result.save_result(r, out)
            print(r.table())
        else:
            r = _look.fit_frames(tg, progress=not args.quiet)
            written = _look.save_frame_result(r, out)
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
