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
    parser.add_argument("--plot", help="write the curve + landscape plot as PNG (one target)")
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
