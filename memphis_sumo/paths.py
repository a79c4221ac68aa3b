"""Where the project's own data lives (the embedded map, built networks, scenarios)."""

from __future__ import annotations

from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parent.parent
OSM_DIR = REPO_ROOT / "osm"
NETWORKS_DIR = REPO_ROOT / "networks"
SCENARIOS_DIR = REPO_ROOT / "scenarios"

STREET_TABLE = OSM_DIR / "uofm_streets.toml"
DEFAULT_OSM = OSM_DIR / "uofm.osm.xml"
DEFAULT_NETWORK_DIR = NETWORKS_DIR / "uofm"
