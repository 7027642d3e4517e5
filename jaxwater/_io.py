"""File output that is never half-written, and the checks of a path before a run writes to it.

Single files (`atomic_path`, `write_bytes`, `write_text`, `write_json`): written to a hidden
temporary beside the target, flushed to disk (fsync of the file), renamed onto the target,
and the folder fsynced, so a crash or a kill leaves the old file or the new one, never a
part of either. The temporary is named ``.NAME.jwtmp-PID-RANDOM.EXT``; the next write into
that folder removes such files whose process is gone (a kill -9 cannot clean up after
itself).

Sets of files (`output_set`): a run that writes several files that belong together (a JSON, a
CSV and the plot of the same results) writes them into a hidden staging folder
``.jwset-PID-RANDOM`` inside the output folder, fsyncs them, then writes ``COMMIT`` (the
list of names) into the staging folder as the commit point, and only then renames each file
into place. A run killed before ``COMMIT`` leaves the old set (its staging folder is removed
by the next run); a run killed after it is finished by the next run (`recover`), which
renames the rest of the set into place: either way every set is all old or all new once a
run has looked at the folder. JSON is strict (RFC 8259): NaN and infinities become ``null``.

`check_out_file` / `check_out_dir` refuse, before any work, an output path that cannot be
written (a folder where a file is wanted and the reverse, a path under a file, a folder
without write permission), with a one-line message naming the option and the fix.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

__all__ = [
    "OutputSet",
    "atomic_path",
    "check_out_dir",
    "check_out_file",
    "clean_stale",
    "output_set",
    "read_text",
    "recover",
    "strict_json",
    "write_bytes",
    "write_json",
    "write_text",
]

TMP_MARK = ".jwtmp-"
SET_PREFIX = ".jwset-"
COMMIT = "COMMIT"
# .NAME.jwtmp-PID-RANDOM.EXT and .jwset-PID-RANDOM: the process id tells a live run's
# temporaries (left alone) from a killed one's (removed)
_TMP_RE = re.compile(r"^\..*\.jwtmp-(\d+)-[^/]*$")
_SET_RE = re.compile(r"^\.jwset-(\d+)-[^/]*$")


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's live process
        return True
    return True


def _fsync_file(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:  # a platform that cannot open folders: the rename is still atomic
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def clean_stale(folder: str | os.PathLike) -> list[Path]:
    """Remove our temporaries (``.NAME.jwtmp-PID-*``) and uncommitted staging folders
    (``.jwset-PID-*`` without ``COMMIT``) in ``folder`` whose process is gone; finish a
    committed set first (`recover`). Returns what was removed."""
    folder = Path(folder)
    removed: list[Path] = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    for e in entries:
        m = _TMP_RE.match(e.name)
        if m and not _alive(int(m.group(1))):
            with contextlib.suppress(OSError):
                if e.is_dir(follow_symlinks=False):
                    shutil.rmtree(e.path)
                else:
                    os.unlink(e.path)
                removed.append(Path(e.path))
            continue
        m = _SET_RE.match(e.name)
        if m and e.is_dir(follow_symlinks=False) and not _alive(int(m.group(1))):
            _finish(Path(e.path), folder)
            with contextlib.suppress(OSError):
                shutil.rmtree(e.path)
            removed.append(Path(e.path))
    if removed:
        _fsync_dir(folder)
    return removed


def recover(folder: str | os.PathLike) -> list[Path]:
    """Bring ``folder`` to a whole state after a killed run: finish committed sets, drop
    uncommitted ones and stale temporaries (`clean_stale`). Every writer here calls it."""
    return clean_stale(folder)


def _finish(stage: Path, folder: Path) -> None:
    """Rename the files of a committed staging folder into ``folder`` (the rest of them)."""
    commit = stage / COMMIT
    if not commit.is_file():
        return
    try:
        names = json.loads(commit.read_text(encoding="utf-8"))
    except (OSError, ValueError):  # COMMIT is written atomically: unreadable means not ours
        return
    for name in names:
        src = stage / name
        if src.exists():
            os.replace(src, folder / name)
    _fsync_dir(folder)


def _tmp_name(path: Path) -> str:
    return f".{path.name}{TMP_MARK}{os.getpid()}-"


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success fsync it, rename it onto ``path``
    and fsync the folder.

    The temporary keeps the target's suffix (so writers that pick a format from the
    extension still work). On an exception the temporary is removed and ``path`` is
    untouched; a killed process's temporaries are removed by the next write into the folder.
    """
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(f"{path} is a folder; give a file name to write")
    path.parent.mkdir(parents=True, exist_ok=True)
    clean_stale(path.parent)
    sfx = suffix if suffix is not None else path.suffix
    fd, tmp = tempfile.mkstemp(prefix=_tmp_name(path), suffix=sfx, dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        # mkstemp makes the file private (0600); give it the usual mode for new files.
        os.chmod(tmp_path, 0o666 & ~_umask())
        _fsync_file(tmp_path)
        os.replace(tmp_path, path)
        _fsync_dir(path.parent)
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


class OutputSet:
    """A set of files written together into ``folder`` (see the module docstring).

    ``path(name)`` is where to write the file ``name`` (inside the staging folder; any writer
    may be used, atomic or not); ``final(p)`` is where a staged path ends up."""

    def __init__(self, folder: Path, stage: Path):
        self.folder, self.stage = folder, stage
        self.names: list[str] = []

    def path(self, name: str) -> Path:
        if Path(name).name != name or name in ("", ".", "..", COMMIT):
            raise ValueError(f"an output set holds plain file names; got {name!r}")
        if name not in self.names:
            self.names.append(name)
        return self.stage / name

    def final(self, p: str | os.PathLike) -> Path:
        p = Path(p)
        return self.folder / p.name if p.parent == self.stage else p

    def _commit(self) -> None:
        missing = [n for n in self.names if not (self.stage / n).is_file()]
        if missing:
            raise RuntimeError(f"output set: {', '.join(missing)} not written")
        for n in self.names:
            _fsync_file(self.stage / n)
        # the commit point: after this the set is finished by whoever comes next
        write_text(self.stage / COMMIT, json.dumps(self.names))
        _fsync_dir(self.stage)
        _finish(self.stage, self.folder)


@contextlib.contextmanager
def output_set(folder: str | os.PathLike) -> Iterator[OutputSet]:
    """Write several files into ``folder`` as one set: all of them or none (module docstring).

    >>> with output_set(out) as s:                # doctest: +SKIP
    ...     write_json(s.path("r.json"), result)
    ...     save_png(s.path("r.png"), image)
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    recover(folder)
    stage = Path(tempfile.mkdtemp(prefix=f"{SET_PREFIX}{os.getpid()}-", dir=folder))
    s = OutputSet(folder, stage)
    try:
        yield s
        s._commit()
    finally:
        shutil.rmtree(stage, ignore_errors=True)


def strict_json(obj: Any) -> Any:
    """``obj`` with every non-finite float (NaN, inf) replaced by None, NumPy scalars and
    arrays as plain Python values: what `json.dumps(..., allow_nan=False)` accepts."""
    if isinstance(obj, dict):
        return {k: strict_json(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [strict_json(v) for v in obj]
    if hasattr(obj, "tolist") and not isinstance(obj, str | bytes):  # NumPy / JAX values
        return strict_json(obj.tolist())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def write_text(path: str | os.PathLike, text: str) -> Path:
    return write_bytes(path, text.encode("utf-8"))


def write_json(path: str | os.PathLike, obj: Any) -> Path:
    """Write ``obj`` as strict JSON (NaN and infinities as null), atomically."""
    text = json.dumps(strict_json(obj), indent=2, sort_keys=False, allow_nan=False)
    return write_text(path, text + "\n")


def read_text(path: str | os.PathLike, what: str = "file") -> str:
    """The UTF-8 text of ``path``; a file that is not UTF-8 is a ValueError naming it (and
    the byte offset), never its contents."""
    path = Path(path)
    data = path.read_bytes()
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ValueError(
            f"{what} {path} is not UTF-8 text (byte {e.start}); save it as UTF-8"
        ) from None


# ---- checks of output paths, before a run does any work -----------------------------------
def _first_existing(path: Path) -> Path:
    p = path
    while not os.path.lexists(p) and p != p.parent:
        p = p.parent
    return p


def _check_parent(path: Path, option: str, start: Path) -> None:
    anc = _first_existing(start)
    if not anc.is_dir():
        raise NotADirectoryError(
            f"{option} {path}: {anc} is not a folder (it is a file), so nothing can be "
            "written under it; choose another path"
        )
    if not os.access(anc, os.W_OK | os.X_OK):
        raise PermissionError(
            f"{option} {path}: no permission to write in {anc}; choose a folder you can write"
        )


def check_out_file(path: str | os.PathLike, option: str = "--out") -> Path:
    """Refuse an output file that cannot be written (a folder, under a file, no write
    permission), naming ``option``. An existing file is fine (it is replaced atomically)."""
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(f"{option} {path} is a folder; give a file name, e.g. {path}/x")
    if os.path.lexists(path) and not path.is_file():
        raise ValueError(f"{option} {path} exists and is not a regular file; choose another path")
    if path.is_file() and not os.access(path.parent, os.W_OK | os.X_OK):
        raise PermissionError(f"{option} {path}: no permission to replace it; choose another path")
    _check_parent(path, option, path.parent)
    return path


def check_out_dir(path: str | os.PathLike, option: str = "--out") -> Path:
    """Refuse an output folder that cannot be written (an existing file, under a file, no
    write permission), naming ``option``."""
    path = Path(path)
    if os.path.lexists(path) and not path.is_dir():
        raise NotADirectoryError(
            f"{option} {path} is a file, not a folder; give a folder (it is made if missing)"
        )
    if path.is_dir():
        if not os.access(path, os.W_OK | os.X_OK):
            raise PermissionError(f"{option} {path}: no permission to write in this folder")
        return path
    _check_parent(path, option, path)
    return path
