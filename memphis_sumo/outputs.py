"""Check an output location before any work starts, so a long run never ends in a traceback
(or loses its results) because its output cannot be written.

`check_output_dir` is for directories a command replaces as a whole (build-network, rasterise,
demo): they must be new, empty or this tool's own output of that kind. `check_output_file` is for
single files (--json, --video, fetch-osm --out). `check_run_dir` is for directories written into
(train, compare). Each raises one `UserError` naming the option and the path.
"""

from __future__ import annotations

import os
import stat
import tempfile
from collections.abc import Iterable
from pathlib import Path

from memphis_sumo.atomic import check_replaceable
from memphis_sumo.errors import UserError


def _writable_parent(path: Path, option: str) -> None:
    """The nearest existing ancestor of `path` must be a directory we may create entries in."""
    parent = path.parent
    while not parent.exists():
        if parent.is_symlink():  # a dangling link: mkdir would fail
            raise UserError(f"{option} {path}: {parent} is a broken symbolic link")
        parent = parent.parent
    if not parent.is_dir():
        raise UserError(f"{option} {path}: {parent} is not a directory")
    _probe(parent, path, option)


def _probe(directory: Path, path: Path, option: str) -> None:
    """Create and remove a hidden entry in `directory`: the only test that also holds for root
    and read-only file systems (os.access does not)."""
    try:
        probe = tempfile.mkdtemp(prefix=f".{path.name or 'out'}.tmp-{os.getpid()}-", dir=directory)
        os.rmdir(probe)
    except OSError as exc:
        raise UserError(f"{option} {path}: cannot write in {directory} ({exc.strerror})") from None


def _absolute(path: Path) -> Path:
    return Path(os.path.abspath(Path(path).expanduser()))


def check_output_dir(
    path: Path, kind: str, option: str = "--out", inputs: Iterable[Path | None] = ()
) -> Path:
    """A directory replaced as a whole: new, empty, or our own `kind`; writable where it goes;
    not holding any of `inputs` (replacing it would delete what the command reads)."""
    out = _absolute(path)
    check_replaceable(out, kind, option)
    for item in inputs:
        if item is None:
            continue
        source = _absolute(item)
        if source == out or out in source.parents:
            raise UserError(
                f"{option} {path}: holds the input {item}, which replacing it would delete; "
                "choose another output directory"
            )
    _writable_parent(out, option)
    return out


def check_run_dir(path: Path, option: str = "--out") -> Path:
    """A directory written into (runs): a directory or missing, and writable."""
    out = _absolute(path)
    if out.exists() and not out.is_dir():
        raise UserError(f"{option} {path}: exists and is not a directory")
    if out.is_dir():
        _probe(out, out, option)
    else:
        _writable_parent(out, option)
    return out


def check_output_file(path: Path | None, option: str) -> Path | None:
    """A single file written atomically: not a directory or device, its parent writable."""
    if path is None:
        return None
    out = _absolute(path)
    if str(path).endswith(os.sep) or out.is_dir():
        raise UserError(f"{option} {path}: is a directory; expected a file path")
    if out.exists():
        mode = out.stat().st_mode
        if not stat.S_ISREG(mode):
            raise UserError(
                f"{option} {path}: exists and is not a regular file (a device, FIFO or socket)"
            )
    _writable_parent(out, option)
    return out
