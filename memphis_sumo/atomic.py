"""Atomic outputs: build into a temporary sibling, rename into place on success.

Directories made here carry a marker file (`OWNER_MARKER`) naming the tool and the kind of
output, so a later run recognises its own output and never replaces a directory it did not
make. Temporary siblings carry the writer's pid (`.NAME.tmp-PID-*`), so the leftovers of a
killed run are removed by the next run once that process is gone.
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
from contextlib import contextmanager
from pathlib import Path

from memphis_sumo.errors import UserError

OWNER_MARKER = ".memphis-sumo.json"
# Outputs written before the marker existed are recognised by these files (all present), per kind.
LEGACY_FILES: dict[str, tuple[str, ...]] = {
    "network build": ("build.json",),
    "track": ("manifest.json", "track.json"),
    "report": ("report.md",),
    "training run": ("config.json", "episodes.csv"),
}
_LEFTOVER = re.compile(r"^\.(?P<name>.+)\.(?:tmp|old)-(?P<pid>\d+)(?:-.*)?$")


def owned_by_us(directory: Path, kind: str) -> bool:
    """Whether `directory` is this tool's output of `kind`: its owner marker says so (or, for
    outputs written before the marker existed, it holds the `LEGACY_FILES` of that kind)."""
    directory = Path(directory)
    try:
        marker = json.loads((directory / OWNER_MARKER).read_text())
        return marker["tool"] == "memphis-sumo" and marker["kind"] == kind
    except (OSError, ValueError, KeyError, TypeError):
        pass
    legacy = LEGACY_FILES.get(kind, ())
    return bool(legacy) and all((directory / name).is_file() for name in legacy)


def check_replaceable(target: Path, kind: str, option: str = "--out") -> None:
    """UserError unless `target` is missing, an empty directory or this tool's own `kind`."""
    target = Path(os.path.abspath(target))
    cwd = Path(os.getcwd())
    if target == cwd or target in cwd.parents:
        raise UserError(
            f"{option} {target}: is (or holds) the current directory, which replacing it would "
            "delete under you; run from outside it or choose another directory"
        )
    if not target.exists() and not target.is_symlink():
        return
    if target.is_symlink():
        raise UserError(f"{option} {target}: is a symbolic link; give the directory it points to")
    if not target.is_dir():
        raise UserError(f"{option} {target}: exists and is not a directory; choose another path")
    if not any(target.iterdir()) or owned_by_us(target, kind):
        return
    raise UserError(
        f"{option} {target}: not empty and not a {kind} written by memphis-sumo (no "
        f"{OWNER_MARKER} of that kind), so it is never replaced; choose a new or empty directory"
    )


def claim_directory(directory: Path, kind: str, option: str = "--out") -> None:
    """Make `directory` ours to write into (a run writes files into it as it goes, nothing is
    replaced as a whole): missing, empty, or already our `kind`; it then carries the marker."""
    directory = Path(directory)
    if directory.is_symlink() or (directory.exists() and not directory.is_dir()):
        raise UserError(f"{option} {directory}: exists and is not a directory; choose another path")
    if directory.is_dir() and any(directory.iterdir()) and not owned_by_us(directory, kind):
        raise UserError(
            f"{option} {directory}: holds files memphis-sumo did not write (no {OWNER_MARKER} of "
            f"a {kind}), which the run would overwrite; choose a new or empty directory"
        )
    directory.mkdir(parents=True, exist_ok=True)
    marker = directory / OWNER_MARKER
    if not marker.is_file():
        marker.write_text(json.dumps({"tool": "memphis-sumo", "kind": kind}) + "\n")


def remove_leftovers(parent: Path, name: str) -> list[Path]:
    """Delete `.NAME.tmp-PID-*` / `.NAME.old-PID` siblings whose process no longer runs."""
    removed = []
    with contextlib.suppress(OSError):
        for entry in Path(parent).iterdir():
            match = _LEFTOVER.match(entry.name)
            if not match or match["name"] != name or _pid_alive(int(match["pid"])):
                continue
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry, ignore_errors=True)
            else:
                entry.unlink(missing_ok=True)
            removed.append(entry)
    return removed


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's live process
        return True
    return True


@contextmanager
def atomic_directory(target: Path, kind: str = "report") -> Iterator[Path]:
    """Yield a temp dir next to `target`; on success replace `target` with it, else delete it.

    An existing `target` is replaced only when it is empty or this tool's own output (see
    `check_replaceable`); the new directory gets the owner marker naming `kind`."""
    target = Path(os.path.abspath(target))  # `--out .` has no name to put a sibling under
    check_replaceable(target, kind)
    target.parent.mkdir(parents=True, exist_ok=True)
    remove_leftovers(target.parent, target.name)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.tmp-{os.getpid()}-", dir=target.parent))
    try:
        os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp makes 0700; outputs are ordinary dirs
        yield tmp
        marker = {"tool": "memphis-sumo", "kind": kind}
        (tmp / OWNER_MARKER).write_text(json.dumps(marker) + "\n")
        check_replaceable(target, kind)  # it may have appeared while we worked
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    old = target.with_name(f".{target.name}.old-{os.getpid()}")
    if target.exists():
        target.rename(old)
    tmp.rename(target)
    shutil.rmtree(old, ignore_errors=True)


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write a file via a temp file in the same directory and os.replace, never half-written."""
    path = Path(os.path.abspath(path))
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_leftovers(path.parent, path.name)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.tmp-{os.getpid()}-", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; outputs are ordinary files
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _umask() -> int:
    """The process umask (read by setting and restoring it)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


def strict_json(data: object) -> str:
    """JSON that strict parsers accept: NaN and infinities become null (json.dumps would write
    the non-standard NaN / Infinity)."""

    def clean(value: object) -> object:
        if isinstance(value, float) and not math.isfinite(value):
            return None
        if isinstance(value, dict):
            return {k: clean(v) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return [clean(v) for v in value]
        return value

    return json.dumps(clean(data), indent=2, allow_nan=False) + "\n"


def atomic_write_json(path: Path, data: object) -> None:
    """`strict_json(data)` written with `atomic_write_bytes`."""
    atomic_write_bytes(path, strict_json(data).encode())
