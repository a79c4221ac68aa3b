"""The Stable-Baselines3 PPO baseline: SB3's defaults, a scenario's envs, a wall-time budget.

Run as `python -m memphis_sumo.experiments.ppo_baseline --scenario S --max-minutes M --seed N
--out DIR` (what `memphis-sumo generalise` starts beside our training run). It writes
`DIR/ppo.zip`, `DIR/episodes.csv` (reward, steps, elapsed seconds per finished episode, for
the learning curves) and `DIR/done.json`. SB3 (the dev extra) is imported only here.
"""

from __future__ import annotations

import argparse
import csv
import json
import time
from pathlib import Path

import numpy as np

NUM_ENVS = 8  # the issue's campus-loop PPO reference used 8 envs; hyperparameters stay SB3's


class PPOPolicy:
    """Our evaluation's Policy protocol over a saved SB3 PPO model (greedy actions)."""

    name = "ppo"

    def __init__(self, path: Path) -> None:
        from stable_baselines3 import PPO

        self.model = PPO.load(str(path), device="cpu")
        self.obs_size = int(self.model.observation_space.shape[0])

    def act(self, obs: np.ndarray) -> np.ndarray:
        action, _ = self.model.predict(np.asarray(obs, dtype=np.float32), deterministic=True)
        return np.asarray(action).reshape(-1)


def train_ppo(scenario: Path, max_minutes: float, seed: int, out: Path) -> dict:
    """Train SB3's PPO (defaults) on the scenario's envs until `max_minutes` of wall time."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.logger import Logger
    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

    from memphis_sumo.scenario import env_factories

    torch.set_num_threads(1)
    out.mkdir(parents=True, exist_ok=True)
    make_env, _ = env_factories(scenario, random_spawn=True)
    venv = VecMonitor(DummyVecEnv([make_env for _ in range(NUM_ENVS)]))
    venv.seed(seed)
    t0 = time.perf_counter()
    deadline = t0 + 60.0 * max_minutes
    rows: list[dict] = []

    class Budget(BaseCallback):
        def _on_step(self) -> bool:
            for info in self.locals.get("infos", []):
                episode = info.get("episode")
                if episode is not None:
                    rows.append(
                        {
                            "episode": len(rows) + 1,
                            "global_step": self.num_timesteps,
                            "reward": float(episode["r"]),
                            "length": int(episode["l"]),
                            "lap_completed": int(bool(info.get("lap_completed", False))),
                            "elapsed_s": round(time.perf_counter() - t0, 3),
                        }
                    )
            return time.perf_counter() < deadline

    model = PPO("MlpPolicy", venv, seed=seed, device="cpu", verbose=0)
    # SB3's default logger makes a folder in the temp directory per model: log nowhere
    model.set_logger(Logger(folder=None, output_formats=[]))
    model.learn(total_timesteps=10**9, callback=Budget())
    model.save(str(out / "ppo.zip"))
    with (out / "episodes.csv").open("w", newline="") as fh:
        fields = ["episode", "global_step", "reward", "length", "lap_completed", "elapsed_s"]
        writer = csv.DictWriter(fh, fieldnames=fields)
        writer.writeheader()
        writer.writerows(rows)
    done = {
        "env_steps": int(model.num_timesteps),
        "episodes": len(rows),
        "wall_s": round(time.perf_counter() - t0, 1),
        "num_envs": NUM_ENVS,
    }
    (out / "done.json").write_text(json.dumps(done) + "\n")
    venv.close()
    return done


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", type=Path, required=True)
    p.add_argument("--max-minutes", type=float, required=True)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, required=True)
    args = p.parse_args(argv)
    print(json.dumps(train_ppo(args.scenario, args.max_minutes, args.seed, args.out)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
