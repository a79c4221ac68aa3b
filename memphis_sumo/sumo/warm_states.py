"""The cache of warmed-up SUMO states: simulate a run's warm-up once per seed, load it after.

Saved states keep full precision and the RNG, so a run loaded from one continues exactly as
every other run loaded from it. The cache lives in the system temp directory, holds at most
`MAX_STATES` files (the least recently used go first; only files named `warm-*.xml.gz` there,
which this module writes), and a state SUMO cannot load is deleted and simulated again.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import tempfile
from pathlib import Path
from typing import Any

from memphis_sumo.sumo.backend import SumoError

log = logging.getLogger(__name__)

WARM_SAVE_OPTIONS = ("--save-state.rng", "true", "--save-state.precision", "10")
MAX_STATES = 64  # ~0.1-1 MB each on the embedded map's scenarios


def cache_directory() -> Path:
    directory = Path(tempfile.gettempdir()) / "memphis_sumo-warm-states"
    directory.mkdir(parents=True, exist_ok=True)
    return directory


def warm_state_file(args: list[str], warm_steps: int) -> Path:
    """Where the SUMO state after `warm_steps` steps of the run `args` is cached.

    The key covers the SUMO version, the command line (net, routes, step length, seed) and
    the size and modification time of the net and routes files, so a rebuilt network never
    reuses a stale state.
    """
    from memphis_sumo.sumo.locate import sumo_version

    stats = []
    for flag in ("-n", "-r"):
        if flag in args:
            f = Path(args[args.index(flag) + 1])
            st = f.stat()
            stats.append([str(f.resolve()), st.st_size, st.st_mtime_ns])
    payload = json.dumps([sumo_version(), list(args), warm_steps, stats, WARM_SAVE_OPTIONS])
    key = hashlib.sha256(payload.encode()).hexdigest()[:24]
    return cache_directory() / f"warm-{key}.xml.gz"


def prune(directory: Path, keep: int = MAX_STATES) -> None:
    """Delete the least recently used states beyond `keep` (ours only: warm-*.xml.gz).
    Another process may prune the same directory at once: a state gone already is skipped."""
    used = []
    for path in directory.glob("warm-*.xml.gz"):
        with contextlib.suppress(FileNotFoundError):
            used.append((path.stat().st_mtime, path))
    used.sort()
    for _, old in used[: max(0, len(used) - keep)]:
        old.unlink(missing_ok=True)


def start_warmed_up(backend: Any, args: list[str], warm_steps: int) -> None:
    """Start `backend` on `args` at the end of the warm-up, from the cached state (simulated
    and saved first if there is none; simulated again if SUMO cannot load the cached one)."""
    if warm_steps <= 0:
        backend.start(args)
        return
    state = warm_state_file(args, warm_steps)
    for attempt in (1, 2):
        if not state.is_file():
            _simulate_and_save(backend, args, warm_steps, state)
        try:
            backend.start([*args, "--load-state", str(state)])
            with contextlib.suppress(FileNotFoundError):  # pruned by another process
                os.utime(state)  # recently used: pruned last
            return
        except SumoError as exc:
            if attempt == 2:
                raise
            log.warning("cached SUMO state %s does not load (%s); simulating it again", state, exc)
            state.unlink(missing_ok=True)


def _simulate_and_save(backend: Any, args: list[str], warm_steps: int, state: Path) -> None:
    log.info("SUMO (%s): warming up traffic for %d steps", backend.name, warm_steps)
    backend.start([*args, *WARM_SAVE_OPTIONS])
    for _ in range(warm_steps):
        backend.step()
    tmp = state.with_name(f".{state.name}.{os.getpid()}.tmp.xml.gz")
    backend.save_state(str(tmp))
    backend.close()
    os.replace(tmp, state)
    prune(state.parent)
