"""Shared fixtures. Headless settings come first, before anything imports pygame/matplotlib."""

from __future__ import annotations

import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("MPLBACKEND", "Agg")

import pytest  # noqa: E402


@pytest.fixture(scope="session")
def uofm_network():
    """The embedded map built in networks/uofm/ (cached: built once, reused across runs)."""
    from memphis_sumo.sumo.build import ensure_network

    return ensure_network()
