"""Locate SUMO: $SUMO_HOME if the user set it, else the eclipse-sumo wheel's `sumo.SUMO_HOME`."""

from __future__ import annotations

import functools
import os
import shutil
import subprocess
from pathlib import Path

from memphis_sumo.errors import SumoNotFoundError

INSTALL_HINT = "install it with `pip install eclipse-sumo libsumo traci sumolib` or set SUMO_HOME"


@functools.lru_cache(maxsize=1)
def sumo_home() -> Path:
    """The SUMO installation directory (holds bin/, tools/, data/)."""
    env = os.environ.get("SUMO_HOME")
    # Importing libsumo sets SUMO_HOME to its data-only `sumo_data` wheel (no bin/, no tools/)
    # when it was unset; that is not the user's choice, so it does not stop us using eclipse-sumo.
    if env and Path(env).name != "sumo_data":
        home = Path(env)
        if not (home / "tools").is_dir():
            raise SumoNotFoundError(f"SUMO_HOME={env} has no tools/ directory; {INSTALL_HINT}")
        return home
    try:
        import sumo  # the eclipse-sumo wheel
    except ImportError:
        raise SumoNotFoundError(f"SUMO is not installed; {INSTALL_HINT}") from None
    return Path(sumo.SUMO_HOME)


def binary(name: str) -> Path:
    """Path of a SUMO executable such as 'sumo', 'netconvert' or 'duarouter'."""
    candidate = sumo_home() / "bin" / name
    if candidate.is_file():
        return candidate
    found = shutil.which(name)
    if found:
        return Path(found)
    raise SumoNotFoundError(f"SUMO binary {name!r} not found under {sumo_home()}; {INSTALL_HINT}")


def tool(relative: str) -> Path:
    """Path of a script under SUMO's tools/ directory, e.g. 'randomTrips.py'."""
    path = sumo_home() / "tools" / relative
    if not path.is_file():
        raise SumoNotFoundError(f"SUMO tool {relative!r} not found under {sumo_home()}/tools")
    return path


@functools.lru_cache(maxsize=1)
def sumo_version() -> str:
    """The version line SUMO prints, e.g. 'Eclipse SUMO sumo 1.28.0'."""
    out = subprocess.run([str(binary("sumo")), "--version"], capture_output=True, text=True)
    return out.stdout.splitlines()[0].strip() if out.stdout else "unknown"
