"""Scenario files: parse and validate one TOML naming every stage (network, track, env, traffic) of a run.

    name = "rush_hour"
    [network]  # memphis_sumo.sumo.build.BuildConfig fields (built on demand, cached) ...
    [network]  # ... or any SUMO net: net_file = "...", routes_file = "..." (paths relative
               #     to the scenario file) ...
    [network]  # ... or a netgenerate net: generate = {type = "spider", seed = 3, ...}
               #     (memphis_sumo.sumo.generate.GenerateConfig, built on demand, cached),
               #     or convert = {osm = "...", open_types = ["highway.raceway"]}
    [track]    # memphis_sumo.track.RasteriseConfig: circuit, mode, resolution; circuit =
               #     "random" with random_seed, length_m = [min, max], random_count (a track
               #     set makes one track per loop) samples loops (memphis_sumo.track.sampling)
    [env]      # memphis_sumo.envs.track_env.TrackEnvConfig: the ego car, sensors, reward
    [traffic]  # memphis_sumo.envs.traffic_config.TrafficConfig; absent/enabled=false: no SUMO

The same file drives `train`, `evaluate` and `traffic`. The track is always rasterised from
the scenario's own SUMO net, so pixels and SUMO metres line up through the track's transform.
A path that starts with `sumo:` is relative to the SUMO installation (e.g.
`sumo:tools/game/racing/spreewaldring.osm`, real OSM data that ships with eclipse-sumo).

A track set trains on several tracks: it lists scenario files without traffic, and its own
[env] table applies to each (the cars' sensors and controls must agree):

    name = "many_streets"
    tracks = ["campus_loop.toml", "tracks/spider.toml"]  # relative to this file
    [env]
    random_spawn = true
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from memphis_sumo import paths
from memphis_sumo.config import from_dict, load_toml
from memphis_sumo.envs.traffic_config import TrafficConfig
from memphis_sumo.errors import UserError

TOP_LEVEL_KEYS = ("name", "description", "network", "track", "env", "traffic", "agent")
TRACK_SET_KEYS = ("name", "description", "tracks", "env", "agent")
SUMO_PREFIX = "sumo:"
DEFAULT_SCENARIO = "light_traffic.toml"


def default_scenario_path() -> Path:
    """The scenario `MemphisTraffic-v0` uses when given none."""
    return paths.SCENARIOS_DIR / DEFAULT_SCENARIO


@dataclass(frozen=True)
class ExternalNetwork:
    """A SUMO net (and optional routes) built elsewhere, used as it is."""

    net_file: Path
    routes_file: Path | None = None
    end_s: float | None = None  # when the routes' departures end (None: SUMO runs dry)


@dataclass(frozen=True)
class RandomCircuit:
    """`circuit = "random"` in [track]: loop `index` of `count` seeded random loops."""

    seed: int = 0
    length_m: tuple[float, float] = (800.0, 3000.0)
    count: int = 1
    index: int = 0


@dataclass(frozen=True)
class SumoFiles:
    """The files SUMO loads for a scenario, and when its traffic ends."""

    net_file: Path
    routes_file: Path | None
    end_s: float | None


@dataclass(frozen=True)
class Scenario:
    """A parsed scenario file (data only: `memphis_sumo.scenario.factories` builds its envs)."""

    name: str
    description: str
    path: Path | None
    network: Any  # BuildConfig | ExternalNetwork
    track: Any  # RasteriseConfig (its net is the scenario's net)
    env: Any  # TrackEnvConfig without track (the scenario sets it)
    traffic: TrafficConfig | None
    random_circuit: RandomCircuit | None = None
    agent: dict[str, Any] = dataclasses.field(default_factory=dict)  # see _agent_table

    @property
    def has_traffic(self) -> bool:
        return self.traffic is not None and self.traffic.enabled

    def sumo_files(self, progress: bool = False) -> SumoFiles:
        """The net and routes, building the network first if it is a (cached) build."""
        if isinstance(self.network, ExternalNetwork):
            return SumoFiles(self.network.net_file, self.network.routes_file, self.network.end_s)
        from memphis_sumo.sumo.generate import GenerateConfig, OsmConvertConfig, generate_network

        if isinstance(self.network, (GenerateConfig, OsmConvertConfig)):
            return SumoFiles(generate_network(self.network), None, None)
        from memphis_sumo.sumo.build import build_network

        build = build_network(self.network, progress=progress)
        return SumoFiles(build.net_file, build.routes_file, float(self.network.end_s))

    def net_file(self) -> Path:
        """The SUMO net without building routes when it is an external one."""
        return _net_path(self.network)

    def track_config(self) -> Any:
        """The RasteriseConfig: a random circuit resolved to its edges (needs the net), and
        the track of a net inside the SUMO installation written under networks/ instead."""
        track = self.track if self.random_circuit is None else self._random_track()
        if track.out is None:
            out = _installation_track_dir(Path(self.net_file()), track)
            if out is not None:
                track = dataclasses.replace(track, out=out)
        return track

    def _random_track(self) -> Any:
        from memphis_sumo.track.netdata import read_net
        from memphis_sumo.track.sampling import random_loops

        rc = self.random_circuit
        lo, hi = rc.length_m
        net = read_net(self.net_file())
        where = f"{self.path}: [track] circuit = 'random'"
        gap = self.env.u_bend_gap_m()  # no loop doubling back tighter than the car turns round
        try:
            loops = random_loops(net, rc.count, rc.seed, lo, hi, min_u_bend_gap_m=gap)
        except UserError as exc:
            raise UserError(f"{where}: {exc}") from None
        name = f"{self.name}-random{rc.seed}-{rc.index}"
        return dataclasses.replace(self.track, circuit=name, edges=loops[rc.index])

    def env_config(self) -> Any:
        """The TrackEnvConfig with the scenario's track (rasterised from the scenario's net)."""
        self.sumo_files()  # make sure the net exists before the track env rasterises it
        return dataclasses.replace(self.env, track=self.track_config())

    def traffic_config(self) -> TrafficConfig:
        return self.traffic if self.traffic is not None else TrafficConfig(enabled=False)


@dataclass(frozen=True)
class TrackSet:
    """A parsed track-set file: several track scenarios (no traffic) trained on together."""

    name: str
    description: str
    path: Path | None
    tracks: tuple[Scenario, ...]
    agent: dict[str, Any] = dataclasses.field(default_factory=dict)  # see _agent_table

    has_traffic = False

    def env_configs(self) -> list[Any]:
        """Each track's TrackEnvConfig (rasterised from its own net)."""
        return [scenario.env_config() for scenario in self.tracks]


def _resolve(base: Path, value: Any) -> Any:
    if isinstance(value, str) and value.startswith(SUMO_PREFIX):
        from memphis_sumo.sumo.locate import sumo_home

        return str(sumo_home() / value[len(SUMO_PREFIX) :])
    if isinstance(value, str):
        p = Path(value).expanduser()
        return str(p if p.is_absolute() else (base / p).resolve())
    return value


def _installation_track_dir(net_file: Path, track: Any) -> Path | None:
    """networks/sumo/<net's path in SUMO>/<circuit>-<mode>-<res>m for a net that ships with
    SUMO (the track build writes next to the net by default, i.e. into the installation)."""
    from memphis_sumo.sumo.locate import sumo_home

    try:
        relative = net_file.resolve().relative_to(sumo_home().resolve())
    except ValueError:
        return None
    leaf = f"{track.circuit or 'network'}-{track.mode}-{track.m_per_px:g}m"
    return paths.NETWORKS_DIR / "sumo" / relative.parent / relative.name.split(".")[0] / leaf


def _net_path(network: Any) -> Path:
    """The net file a scenario's network is (or will be, once built) at."""
    if isinstance(network, ExternalNetwork):
        return network.net_file
    from memphis_sumo.sumo.generate import GenerateConfig, OsmConvertConfig, net_file

    if isinstance(network, (GenerateConfig, OsmConvertConfig)):
        return net_file(network)
    return Path(network.out) / f"{network.name}.net.xml"


def _network(data: Any, base: Path, where: str, stem: str) -> Any:
    if not isinstance(data, dict):
        raise UserError(f"{where}: expected a table, got {type(data).__name__}")
    data = dict(data)
    if "convert" in data:
        from memphis_sumo.sumo.generate import OsmConvertConfig

        _check_keys(where, data, ("convert",))
        if not isinstance(data["convert"], dict):
            raise UserError(f"{where}.convert: expected a table like {{osm = '...'}}")
        table = dict(data["convert"])
        if "osm" in table:
            table["osm"] = _resolve(base, table["osm"])
        config = from_dict(OsmConvertConfig, table, f"{where}.convert")
        if not Path(config.osm).is_file():
            raise UserError(f"{where}.convert.osm: OSM file {config.osm} not found")
        return config
    if "generate" in data:
        from memphis_sumo.sumo.generate import GenerateConfig

        _check_keys(where, data, ("generate",))
        if not isinstance(data["generate"], dict):
            raise UserError(f"{where}.generate: expected a table like {{type = 'grid'}}")
        return from_dict(GenerateConfig, data["generate"], f"{where}.generate")
    if "net_file" in data:
        for key in ("net_file", "routes_file"):
            if key in data:
                data[key] = _resolve(base, data[key])
        net = from_dict(ExternalNetwork, data, where)
        if not net.net_file.is_file():
            raise UserError(f"{where}.net_file: SUMO net {net.net_file} not found")
        if net.routes_file is not None and not net.routes_file.is_file():
            raise UserError(f"{where}.routes_file: SUMO routes {net.routes_file} not found")
        return net
    from memphis_sumo.sumo.build import BuildConfig

    for key in ("osm", "out"):
        if key in data:
            data[key] = _resolve(base, data[key])
    config = from_dict(BuildConfig, data, where)
    if "osm" in data and not Path(config.osm).is_file():
        raise UserError(f"{where}.osm: OSM file {config.osm} not found")
    if "out" not in data and data:
        # own build directory, so scenarios with different traffic do not rebuild each other
        config = dataclasses.replace(config, out=paths.NETWORKS_DIR / f"{config.name}-{stem}")
    return config


RANDOM_KEYS = {"random_seed": "seed", "length_m": "length_m", "random_count": "count"}


def _random_circuit(data: dict[str, Any], where: str) -> RandomCircuit | None:
    """Pop the random-circuit keys from a [track] table (circuit = "random" needs them)."""
    given = {RANDOM_KEYS[k]: data.pop(k) for k in list(data) if k in RANDOM_KEYS}
    if data.get("circuit") != "random":
        if given:
            key = next(k for k, v in RANDOM_KEYS.items() if v in given)
            raise UserError(f'{where}.{key}: only with circuit = "random"')
        return None
    for key in ("via", "via_xy", "edges", "circuits_file"):
        if key in data:
            raise UserError(f"{where}.{key}: a random circuit is sampled; remove this key")
    rc = from_dict(RandomCircuit, given, where)
    lo, hi = rc.length_m
    if not (0 < lo <= hi and hi < float("inf")):
        raise UserError(
            f"{where}.length_m: expected [min, max] with 0 < min <= max, got {[lo, hi]}"
        )
    if not 0 <= rc.seed <= 2**31 - 1:
        raise UserError(f"{where}.random_seed: expected 0..{2**31 - 1}, got {rc.seed}")
    if not 1 <= rc.count <= 100:
        raise UserError(f"{where}.random_count: expected 1..100, got {rc.count}")
    return rc


def _track(data: Any, net_file: Path, where: str) -> Any:
    from memphis_sumo.track import RasteriseConfig

    if not isinstance(data, dict):
        raise UserError(f"{where}: expected a table, got {type(data).__name__}")
    if "net" in data:
        raise UserError(f"{where}.net: the track is rasterised from [network]; remove this key")
    config = from_dict(RasteriseConfig, data, where)
    return dataclasses.replace(config, net=net_file)


def _env(data: Any, where: str) -> Any:
    from memphis_sumo.envs.track_env import TrackEnvConfig

    if not isinstance(data, dict):
        raise UserError(f"{where}: expected a table, got {type(data).__name__}")
    for key in ("track", "track_dir"):
        if key in data:
            raise UserError(f"{where}.{key}: set the track in the [track] table instead")
    return from_dict(TrackEnvConfig, data, where)


def load_scenario(path: Path) -> Scenario | TrackSet:
    """Parse and validate a scenario or track-set file; any bad key, type or file is a
    UserError naming it."""
    path = Path(path)
    data = load_toml(path)
    if "tracks" in data:
        return _track_set(path, data)
    return _scenario(path, data)


def _check_keys(where: str, data: dict[str, Any], allowed: tuple[str, ...]) -> None:
    unknown = sorted(set(data) - set(allowed))
    if unknown:
        raise UserError(
            f"{where}: unknown key {unknown[0]!r} (expected one of: {', '.join(allowed)})"
        )


def _track_set(path: Path, data: dict[str, Any]) -> TrackSet:
    where = str(path)
    _check_keys(where, data, TRACK_SET_KEYS)
    files = data["tracks"]
    if not isinstance(files, list) or not files or not all(isinstance(f, str) for f in files):
        raise UserError(f"{where}: tracks: expected a non-empty list of scenario files")
    env_overrides = data.get("env", {})
    if not isinstance(env_overrides, dict):
        raise UserError(f"{where}: [env]: expected a table, got {type(env_overrides).__name__}")
    _env(env_overrides, f"{where}: [env]")  # the same checks as a scenario's [env]
    base = path.resolve().parent
    tracks = []
    for name in files:
        track_path = Path(_resolve(base, name))
        if not track_path.is_file():
            raise UserError(f"{where}: tracks: scenario file {track_path} not found")
        track_data = load_toml(track_path)
        if "tracks" in track_data:
            raise UserError(f"{where}: tracks: {track_path} is a track set itself")
        if "agent" in track_data:
            raise UserError(
                f"{track_path}: [agent]: a track of the set {where} cannot set the agent "
                "(move the table into the track set)"
            )
        if not isinstance(track_data.get("env", {}), dict):
            raise UserError(f"{track_path}: [env]: expected a table")
        track_data["env"] = {**track_data.get("env", {}), **env_overrides}
        scenario = _scenario(track_path, track_data)
        if scenario.has_traffic:
            raise UserError(f"{where}: tracks: {track_path} has SUMO traffic (tracks are empty)")
        tracks.extend(_expand_random(scenario))
    names = [t.name for t in tracks]
    if len(set(names)) < len(names):
        twice = next(n for n in names if names.count(n) > 1)
        raise UserError(f"{where}: tracks: two tracks are named {twice!r}")
    description = data.get("description", "")
    name = str(data.get("name", path.stem))
    return TrackSet(name, str(description), path, tuple(tracks), _agent_table(data, where))


def _agent_table(data: dict[str, Any], where: str) -> dict[str, Any]:
    """The [agent] table: AgentConfig fields a model trained on this scenario uses, applied
    over `--profile` and under `--agent` (as rl-baselines3-zoo keeps hyperparameters per env).
    Here: a table, without algo or profile; its fields and values are checked where the
    config is built (`commands.train.agent_config`, naming this file)."""
    table = data.get("agent", {})
    if not isinstance(table, dict):
        raise UserError(f"{where}: [agent]: expected a table, got {type(table).__name__}")
    for key in ("algo", "profile"):
        if key in table:
            raise UserError(f"{where}: [agent]: {key} is chosen by train --{key}, not the file")
    return dict(table)


def _expand_random(scenario: Scenario) -> list[Scenario]:
    """A track with `random_count = N` is N tracks in a track set: loops 0..N-1."""
    rc = scenario.random_circuit
    if rc is None or rc.count == 1:
        return [scenario]
    return [
        dataclasses.replace(
            scenario,
            name=f"{scenario.name}-{i}",
            random_circuit=dataclasses.replace(rc, index=i),
        )
        for i in range(rc.count)
    ]


def _scenario(path: Path, data: dict[str, Any]) -> Scenario:
    where = str(path)
    _check_keys(where, data, TOP_LEVEL_KEYS)
    name = data.get("name", path.stem)
    description = data.get("description", "")
    for key, value in (("name", name), ("description", description)):
        if not isinstance(value, str):
            raise UserError(f"{where}: {key}: expected a string, got {value!r}")
    base = path.resolve().parent
    network = _network(data.get("network", {}), base, f"{where}: [network]", path.stem)
    track_data = data.get("track", {})
    random_circuit = None
    if isinstance(track_data, dict):
        track_data = dict(track_data)
        random_circuit = _random_circuit(track_data, f"{where}: [track]")
    track = _track(track_data, _net_path(network), f"{where}: [track]")
    env = _env(data.get("env", {}), f"{where}: [env]")
    traffic = None
    if "traffic" in data:
        traffic = from_dict(TrafficConfig, data["traffic"], f"{where}: [traffic]")
        if traffic.enabled and isinstance(network, ExternalNetwork) and not network.routes_file:
            raise UserError(
                f"{where}: [traffic] needs [network].routes_file (no routes, no traffic)"
            )
        if traffic.enabled and type(network).__name__ in ("GenerateConfig", "OsmConvertConfig"):
            raise UserError(f"{where}: [traffic] needs routes; a generated net has none")
    return Scenario(
        name=name,
        description=description,
        path=path,
        network=network,
        track=track,
        env=env,
        traffic=traffic,
        random_circuit=random_circuit,
        agent=_agent_table(data, where),
    )
