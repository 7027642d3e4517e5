"""`jaxwater` console script: one subcommand per module, imported only when used.

Each entry of `COMMANDS` names a module with ``register(parser)`` (adds its arguments) and
``main(args) -> int``. Add a line here to add a command; keep heavy imports inside modules.
"""

from __future__ import annotations

import argparse
import errno
import importlib
import sys

# name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("jaxwater.demo", "the main job: solver demo, experiments, renders and a fit"),
    "experiments": ("jaxwater.experiments", "the paper's six experiments: table, JSON and CSV"),
    "fit": ("jaxwater.fit._cli", "fit spring and damping to a target settling look (TOML)"),
    "sweep": ("jaxwater.fit._sweep_cli", "a look atlas: a settling test over a parameter grid"),
    "solver-demo": (
        "jaxwater.demo",
        "a body's push on the paper pool: sag/settling table and plot",
    ),
    "play": ("jaxwater.play", "the interactive pool in a real-time window (or headless)"),
    "render": ("jaxwater.figures", "render the paper's figures, montages and an MP4 (headless)"),
}


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The argument parser; with ``only``, import and register just that command's module
    (so ``jaxwater play`` does not import the fitting module, and ``--help`` imports none)."""
    from . import __version__

    parser = argparse.ArgumentParser(prog="jaxwater", description="Interactive mesh-based water.")
    parser.add_argument("--version", action="version", version=f"jaxwater {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_) in COMMANDS.items():
        p = sub.add_parser(name, help=help_, description=help_)
        p.set_defaults(_module=module, _name=name)
        if name == only:
            mod = importlib.import_module(module)
            register = getattr(mod, f"register_{name.replace('-', '_')}", None) or mod.register
            register(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    only = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(only if only in COMMANDS else None)
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 2
    mod = importlib.import_module(args._module)
    run = getattr(mod, f"main_{args._name.replace('-', '_')}", None) or mod.main
    try:
        return int(run(args) or 0)
    except (ValueError, TypeError, OSError, RuntimeError) as e:
        if isinstance(e, RuntimeError) and not _is_path_error(e):
            raise
        # Bad input: a clear one-line message, not a traceback.
        print(f"jaxwater {args.command}: error: {one_line(e)}", file=sys.stderr)
        return 2


# what to do about each OS error a user's path can cause
_FIXES = {
    IsADirectoryError: "it is a folder; give a file name",
    NotADirectoryError: "a part of the path is a file, not a folder; choose another path",
    FileExistsError: "it exists (as a file where a folder is needed?); choose another path",
    PermissionError: "no permission; choose a path you can write (or read)",
    FileNotFoundError: "it does not exist; check the path",
}


def _is_path_error(e: BaseException) -> bool:
    # pathlib's resolve(strict=True) raises RuntimeError("Symlink loop ...") on Python 3.11
    return isinstance(e, RuntimeError) and "symlink loop" in str(e).lower()


def one_line(e: BaseException) -> str:
    """A user's mistake as one line: an OS error names its path and the fix."""
    if isinstance(e, UnicodeDecodeError):
        return f"a file is not UTF-8 text (byte {e.start}); save it as UTF-8"
    if isinstance(e, OSError) and e.filename is not None:
        fix = next((f for t, f in _FIXES.items() if isinstance(e, t)), None)
        if e.errno == errno.ELOOP:
            fix = "it is a symlink loop; point it at a real file"
        where = f"{e.filename}" + (f" -> {e.filename2}" if e.filename2 else "")
        return f"{where}: {e.strerror or type(e).__name__}" + (f" ({fix})" if fix else "")
    if _is_path_error(e):
        return f"{e} (a symlink loop; point it at a real file)"
    return " ".join(str(e).split("\n")) if str(e) else type(e).__name__


if __name__ == "__main__":
    sys.exit(main())
