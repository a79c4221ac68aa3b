"""A sweep file: the search space over agent and env config fields, the seeds and the budget.

Read and validated without Ray (every bad key or value is one `UserError` naming the file and
key); `param_space()` turns it into Tune's search space when the sweep runs. Layout:

    [sweep]   name, algo, profile, seeds, num_samples, scheduler ("fifo" | "asha"),
              grace_period, reduction_factor, scenario, max_episode_steps
    [train]   fixed TrainConfig budget fields (max_env_steps, eval_every_steps, ...)
    [agent]   AgentConfig fields: a value, or a search table (see SEARCH_KINDS)
    [env]     TrackEnvConfig fields: a value, or a search table

A search table has exactly one key: `{grid = [...]}` (every value, crossed with the other grids),
`{choice = [...]}` (a random pick per sample), `{uniform = [low, high]}` or
`{loguniform = [low, high]}` (float fields only). The random fields are drawn here, `num_samples`
points from `sample_seed`, and every point is crossed with the grids and the seeds: the seeds of
one point share its values, so a config's score can be averaged over seeds.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from memphis_sumo.config import from_dict, load_toml, to_dict
from memphis_sumo.errors import UserError

SEARCH_KINDS = ("grid", "choice", "uniform", "loguniform")
SCHEDULERS = ("fifo", "asha")
SWEEP_KEYS = (
    "name",
    "algo",
    "profile",
    "seeds",
    "num_samples",
    "sample_seed",
    "scheduler",
    "grace_period",
    "reduction_factor",
    "scenario",
    "max_episode_steps",
)
# TrainConfig fields a sweep file may fix ([train]); the rest are set per trial
TRAIN_KEYS = (
    "episodes",
    "max_minutes",
    "max_env_steps",
    "num_envs",
    "eval_every_steps",
    "eval_episodes",
    "confirm_episodes",
    "eval_seed",
    "torch_threads",
)
# where a trial's train/eval env differ: ours to set (random spawns; the training episode cut)
ENV_RESERVED = ("random_spawn", "render_view", "render_size_px", "render_fps")


@dataclass(frozen=True)
class Dimension:
    """One searched field: how it is searched and over which values (or bounds)."""

    kind: str  # one of SEARCH_KINDS
    values: tuple[Any, ...]

    def draw(self, rng: Any) -> Any:
        """One random value (choice, uniform, loguniform) from numpy Generator `rng`."""
        if self.kind == "choice":
            return self.values[int(rng.integers(len(self.values)))]
        low, high = self.values
        if self.kind == "uniform":
            return float(rng.uniform(low, high))
        return float(math.exp(rng.uniform(math.log(low), math.log(high))))


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep file."""

    path: Path
    name: str
    algo: str = "dqn"
    profile: str = "paper"
    seeds: tuple[int, ...] = (0,)
    num_samples: int = 1  # points drawn from the random fields
    sample_seed: int = 0
    scheduler: str = "fifo"
    grace_period: int = 1  # ASHA: evaluations every trial gets before it can be stopped
    reduction_factor: int = 2  # ASHA: keep the best 1/reduction_factor at each rung
    scenario: str | None = None
    max_episode_steps: int | None = None  # training episodes' cut (evaluation: the env's own)
    train: dict[str, Any] = field(default_factory=dict)
    agent: dict[str, Any] = field(default_factory=dict)  # value or Dimension per field
    env: dict[str, Any] = field(default_factory=dict)

    def searched(self) -> dict[str, Dimension]:
        """The searched fields as `agent.X` / `env.X` -> Dimension."""
        out = {f"agent.{k}": v for k, v in self.agent.items() if isinstance(v, Dimension)}
        out.update({f"env.{k}": v for k, v in self.env.items() if isinstance(v, Dimension)})
        return out

    def max_evaluations(self) -> int:
        """Periodic evaluations a full trial reports (ASHA's max_t), at least 1."""
        steps = self.train.get("max_env_steps")
        every = self.train.get("eval_every_steps", 5_000)
        return max(1, (steps // every + 1) if steps else 100)

    def points(self) -> list[dict[str, Any]]:
        """The drawn values of the random fields (`agent.X` / `env.X`), one dict per sample."""
        import numpy as np

        random = {k: d for k, d in self.searched().items() if d.kind != "grid"}
        if not random:
            return [{}]
        rng = np.random.default_rng(self.sample_seed)
        return [
            {k: d.draw(rng) for k, d in sorted(random.items())} for _ in range(self.num_samples)
        ]

    def param_space(self, runs_root: str | None) -> dict[str, Any]:
        """Tune's param_space: grids (the fields', the drawn points', the seeds'), the rest fixed."""
        from ray import tune

        def gridded(table: dict[str, Any]) -> dict[str, Any]:
            return {
                k: tune.grid_search(list(v.values)) if isinstance(v, Dimension) else v
                for k, v in table.items()
                if not isinstance(v, Dimension) or v.kind == "grid"
            }

        points = self.points()
        return {
            "seed": tune.grid_search(list(self.seeds)),
            "point": tune.grid_search(list(range(len(points)))),
            "points": points,
            "agent": gridded(self.agent),
            "env": gridded(self.env),
            "algo": self.algo,
            "profile": self.profile,
            "train": dict(self.train),
            "scenario": self.scenario,
            "max_episode_steps": self.max_episode_steps,
            "runs_root": runs_root,
        }


def trial_values(config: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """A trial's `agent` and `env` field values: its grid values plus its drawn point's."""
    tables = {"agent": dict(config["agent"]), "env": dict(config["env"])}
    for key, value in config["points"][config["point"]].items():
        table, name = key.split(".", 1)
        tables[table][name] = value
    return tables


def load_sweep(path: Path) -> SweepSpec:
    """Read and validate a sweep file; any bad key or value is a UserError naming it."""
    from memphis_sumo.agents.algorithms import ALGO_NAMES, AgentConfig, make_config
    from memphis_sumo.envs.track_env import TrackEnvConfig
    from memphis_sumo.scenario.files import load_scenario

    path = Path(path)
    data = load_toml(path)
    _known(path, "", data, ("sweep", "train", "agent", "env"))
    tables = {}
    for name in ("sweep", "train", "agent", "env"):
        table = data.get(name, {})
        if not isinstance(table, dict):
            raise UserError(f"{path}: [{name}]: expected a table, got {table!r}")
        tables[name] = table
    sweep = tables["sweep"]
    _known(path, "[sweep].", sweep, SWEEP_KEYS)

    name = _typed(path, "[sweep].name", sweep.get("name", path.stem), str)
    if not name or any(c in name for c in "/\\ ") or name.startswith("."):
        raise UserError(f"{path}: [sweep].name: expected a name without spaces or /, got {name!r}")
    algo = _typed(path, "[sweep].algo", sweep.get("algo", "dqn"), str)
    if algo not in ALGO_NAMES:
        raise UserError(
            f"{path}: [sweep].algo: expected one of {', '.join(ALGO_NAMES)}, got {algo!r}"
        )
    profile = _typed(path, "[sweep].profile", sweep.get("profile", "paper"), str)
    if profile not in ("paper", "tuned"):
        raise UserError(f"{path}: [sweep].profile: expected 'paper' or 'tuned', got {profile!r}")
    seeds = _seeds(path, sweep.get("seeds", 1))
    num_samples = _positive(path, "[sweep].num_samples", sweep.get("num_samples", 1))
    sample_seed = sweep.get("sample_seed", 0)
    if isinstance(sample_seed, bool) or not isinstance(sample_seed, int) or sample_seed < 0:
        raise UserError(
            f"{path}: [sweep].sample_seed: expected an integer >= 0, got {sample_seed!r}"
        )
    scheduler = _typed(path, "[sweep].scheduler", sweep.get("scheduler", "fifo"), str)
    if scheduler not in SCHEDULERS:
        raise UserError(
            f"{path}: [sweep].scheduler: expected one of {', '.join(SCHEDULERS)}, got {scheduler!r}"
        )
    grace = _positive(path, "[sweep].grace_period", sweep.get("grace_period", 1))
    reduction = _positive(path, "[sweep].reduction_factor", sweep.get("reduction_factor", 2))
    if reduction < 2:
        raise UserError(f"{path}: [sweep].reduction_factor: expected >= 2, got {reduction}")
    scenario = sweep.get("scenario")
    if scenario is not None:
        scenario_path = Path(_typed(path, "[sweep].scenario", scenario, str))
        if not scenario_path.is_absolute():
            scenario_path = (path.parent / scenario_path).resolve()
        if not scenario_path.is_file():
            raise UserError(f"{path}: [sweep].scenario: file not found: {scenario_path}")
        scenario = str(scenario_path)
    cut = sweep.get("max_episode_steps")
    if cut is not None:
        cut = _positive(path, "[sweep].max_episode_steps", cut)

    # [train]: fixed budget fields, checked by TrainConfig itself
    from memphis_sumo.agents.train import TrainConfig

    train = tables["train"]
    _known(path, "[train].", train, TRAIN_KEYS)
    from_dict(TrainConfig, train, f"{path}: [train]")
    if train.get("eval_episodes", 20) < 1:
        raise UserError(
            f"{path}: [train].eval_episodes: expected >= 1 (each evaluation is what a trial "
            f"reports to Tune), got {train['eval_episodes']}"
        )

    # [agent] and [env]: every candidate value must make a valid config
    traffic = scenario is not None and load_scenario(Path(scenario)).has_traffic
    base_agent = to_dict(make_config(algo, profile, traffic=traffic))
    agent = _space(path, "agent", tables["agent"], AgentConfig, base_agent, ("profile",))
    env = _space(path, "env", tables["env"], TrackEnvConfig, {}, ENV_RESERVED + ("track",))
    if "algo" in agent:
        choices = agent["algo"].values if isinstance(agent["algo"], Dimension) else [agent["algo"]]
        for value in choices:  # each algorithm's profile defaults, with the fixed fields
            fixed = {k: v for k, v in agent.items() if not isinstance(v, Dimension)}
            fixed.pop("algo")
            base = to_dict(make_config(value, profile, traffic=traffic))
            from_dict(AgentConfig, {**base, **fixed}, f"{path}: [agent] (algo {value!r})")

    return SweepSpec(
        path=path,
        name=name,
        algo=algo,
        profile=profile,
        seeds=seeds,
        num_samples=num_samples,
        sample_seed=sample_seed,
        scheduler=scheduler,
        grace_period=grace,
        reduction_factor=reduction,
        scenario=scenario,
        max_episode_steps=cut,
        train=dict(train),
        agent=agent,
        env=env,
    )


def _known(path: Path, prefix: str, table: dict[str, Any], keys: tuple[str, ...]) -> None:
    unknown = sorted(set(table) - set(keys))
    if unknown:
        where = f"[{unknown[0]}]" if not prefix else f"{prefix}{unknown[0]}"
        raise UserError(f"{path}: {where}: unknown key (expected one of: {', '.join(keys)})")


def _typed(path: Path, where: str, value: Any, tp: type) -> Any:
    if not isinstance(value, tp) or isinstance(value, bool) and tp is not bool:
        raise UserError(f"{path}: {where}: expected a {tp.__name__}, got {value!r}")
    return value


def _positive(path: Path, where: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise UserError(f"{path}: {where}: expected an integer >= 1, got {value!r}")
    return value


def _seeds(path: Path, value: Any) -> tuple[int, ...]:
    """`seeds = N` (seeds 0..N-1) or an explicit list of distinct integers."""
    if isinstance(value, int) and not isinstance(value, bool) and value >= 1:
        return tuple(range(value))
    if (
        isinstance(value, list)
        and value
        and all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in value)
        and len(set(value)) == len(value)
    ):
        return tuple(value)
    raise UserError(
        f"{path}: [sweep].seeds: expected a count >= 1 or a list of distinct integers >= 0, "
        f"got {value!r}"
    )


def _space(
    path: Path,
    table_name: str,
    table: dict[str, Any],
    cls: type,
    base: dict[str, Any],
    reserved: tuple[str, ...],
) -> dict[str, Any]:
    """Fixed values and Dimensions of one table, each candidate value checked against `cls`."""
    allowed = tuple(f.name for f in dataclasses.fields(cls) if f.name not in reserved)
    _known(path, f"[{table_name}].", table, allowed)
    hints = typing.get_type_hints(cls)
    where = f"{path}: [{table_name}]"
    table = {k: _resolve_paths(path, hints[k], v) for k, v in table.items()}
    fixed = {k: v for k, v in table.items() if not _is_search(v)}
    from_dict(cls, {**base, **fixed}, where)
    out: dict[str, Any] = {}
    for key, value in table.items():
        if not _is_search(value):
            out[key] = value
            continue
        spot = f"{where}.{key}"
        if len(value) != 1 or next(iter(value)) not in SEARCH_KINDS:
            raise UserError(
                f"{spot}: a search table has one key, one of {', '.join(SEARCH_KINDS)} "
                f"(got {', '.join(value) or 'none'})"
            )
        kind, values = next(iter(value.items()))
        if not isinstance(values, list) or not values:
            raise UserError(f"{spot}.{kind}: expected a non-empty list, got {values!r}")
        if kind in ("uniform", "loguniform"):
            if hints[key] is not float:
                raise UserError(f"{spot}.{kind}: only float fields take a range ({key} is not)")
            if len(values) != 2 or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                for v in values
            ):
                raise UserError(f"{spot}.{kind}: expected [low, high] numbers, got {values!r}")
            low, high = float(values[0]), float(values[1])
            if not low < high or (kind == "loguniform" and low <= 0):
                need = "0 < low < high" if kind == "loguniform" else "low < high"
                raise UserError(f"{spot}.{kind}: expected {need}, got {values!r}")
            values = [low, high]
        for i, candidate in enumerate(values):  # a bad one: "<file>: [table].key: ..."
            checked = from_dict(cls, {**base, **fixed, key: candidate}, where)
            values[i] = to_dict(checked)[key]
        out[key] = Dimension(kind, tuple(values))
    return out


def _resolve_paths(path: Path, hint: Any, value: Any) -> Any:
    """Relative paths of Path fields, resolved against the sweep file's directory (trials run
    in their own working directories)."""
    if Path not in (hint, *typing.get_args(hint)):
        return value
    if isinstance(value, str) and not Path(value).is_absolute():
        return str((path.parent / value).resolve())
    if isinstance(value, dict):
        return {
            k: [_resolve_paths(path, hint, v) for v in vs] if isinstance(vs, list) else vs
            for k, vs in value.items()
        }
    return value


def _is_search(value: Any) -> bool:
    return isinstance(value, dict)
