"""Run a sweep on Ray Tune (a local Ray, or a cluster) and write its report.

Without an address a local Ray starts in this process with this machine's cores; each trial
takes one CPU (libsumo allows one simulation per process, so a trial is one worker process;
Tune reuses that process for the next trial, so imports and the track load are paid once per
CPU). A failed trial is reported with its error and the others go on; Ctrl-C stops the sweep
with its state saved, and `resume=True` continues it (Tune's restore) without rerunning
finished trials. The report (`report.md`, `results.json`, `scores.png`) lists every trial and
the best config (highest mean over seeds of each trial's best evaluation score).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from memphis_sumo.atomic import atomic_directory
from memphis_sumo.errors import UserError
from memphis_sumo.tune.space import SweepSpec, trial_values

OBJECT_STORE_BYTES = 100 * 2**20  # trials pass only small configs and metrics through Ray


@contextmanager
def ray_session(address: str | None = None, num_cpus: int | None = None) -> Iterator[float]:
    """Start a local Ray (`address` None) or join a cluster; yields its CPU count; shuts down."""
    import ray

    if address is None:
        kwargs: dict[str, Any] = {
            "address": "local",  # a fresh in-process Ray, even if RAY_ADDRESS is set
            "num_cpus": num_cpus or os.cpu_count() or 1,
            "include_dashboard": False,
            "object_store_memory": OBJECT_STORE_BYTES,
        }
    elif num_cpus is not None:
        raise UserError("--num-cpus: only for a local Ray (a cluster's nodes declare their own)")
    else:
        kwargs = {"address": address}
    try:
        ray.init(**kwargs)
    except (ConnectionError, ValueError) as exc:
        raise UserError(f"--address {address}: cannot join the Ray cluster ({exc})") from None
    try:
        yield float(ray.cluster_resources().get("CPU", 0))
    finally:
        ray.shutdown()


def trial_error(error: BaseException) -> str:
    """One line for a trial's error: the original exception's type and message."""
    cause = getattr(error, "cause", None) or error
    lines = [line for line in str(cause).splitlines() if line.strip()]
    return f"{type(cause).__name__}: {lines[-1] if lines else ''}".strip()


def trial_statuses(results: Any, experiment: str) -> dict[str, str]:
    """Trial path -> status (TERMINATED, ERROR, RUNNING, PENDING, ...) as the experiment state
    on storage records it: what a resume acts on. (After Ctrl-C, Tune's in-memory trials all
    read TERMINATED; the saved state keeps the interrupted ones RUNNING or PENDING.)"""
    trials = getattr(getattr(results, "_experiment_analysis", None), "trials", [])
    saved = _saved_statuses(experiment)
    return {t.path: saved.get(t.trial_id, t.status) for t in trials}


def _saved_statuses(experiment: str) -> dict[str, str]:
    """Trial id -> status from the newest experiment_state-*.json under `experiment`."""
    import pyarrow.fs

    try:
        fs, root = pyarrow.fs.FileSystem.from_uri(experiment)
        infos = fs.get_file_info(pyarrow.fs.FileSelector(root))
        states = sorted(i.path for i in infos if Path(i.path).name.startswith("experiment_state"))
        if not states:
            return {}
        with fs.open_input_stream(states[-1]) as fh:
            state = json.loads(fh.read())
    except (OSError, ValueError):
        return {}
    out = {}
    for entry in state.get("trial_data", []):
        trial = json.loads(entry[0])
        out[trial["trial_id"]] = trial["status"]
    return out


@dataclass(frozen=True)
class SweepResult:
    """What a sweep produced: one row per trial, the best config, where the report is."""

    rows: list[dict[str, Any]]
    best: dict[str, Any] | None
    report_dir: Path
    experiment: str  # Tune's experiment path (what a resume restores)
    interrupted: bool

    @property
    def failed(self) -> list[dict[str, Any]]:
        return [r for r in self.rows if r["status"] == "ERROR"]


def run_sweep(
    spec: SweepSpec,
    out_dir: Path,
    storage: str | None = None,
    address: str | None = None,
    num_cpus: int | None = None,
    resume: bool = False,
    print_status: Callable[[str], None] = print,
    verbose: int = 1,
) -> SweepResult:
    """Run (or resume) the sweep; the report goes to `<out_dir>/report/`."""
    from ray import tune

    from memphis_sumo.tune.trainable import sweep_trial

    out_dir = Path(out_dir)
    if storage is None:
        storage = str((out_dir / "tune").resolve())
    local = "://" not in storage
    if local:
        storage = str(Path(storage).resolve())
    experiment = f"{storage.rstrip('/')}/{spec.name}"
    runs_root = f"{experiment}/runs" if local else None  # a URI: runs sync as artifacts
    trainable = tune.with_resources(sweep_trial, {"cpu": 1})
    with ray_session(address, num_cpus) as cpus:
        exists = tune.Tuner.can_restore(experiment)
        if resume and not exists:
            raise UserError(f"--resume: no stopped sweep to resume at {experiment}")
        if exists and not resume:
            raise UserError(
                f"{experiment}: already holds this sweep; use --resume or another --out"
            )
        print_status(
            f"[sweep] {spec.name}: trials on {cpus:g} CPUs (one each); Tune files: {experiment}"
        )
        if resume:
            tuner = tune.Tuner.restore(experiment, trainable, resume_unfinished=True)
        else:
            tuner = tune.Tuner(
                trainable,
                param_space=spec.param_space(runs_root),
                tune_config=tune.TuneConfig(
                    metric="score",
                    mode="max",
                    scheduler=_scheduler(spec),
                    trial_name_creator=_trial_name,
                    reuse_actors=True,  # a worker process trains trial after trial (warm)
                ),
                run_config=tune.RunConfig(
                    name=spec.name,
                    storage_path=storage,
                    failure_config=tune.FailureConfig(max_failures=0, fail_fast=False),
                    sync_config=tune.SyncConfig(sync_artifacts=not local),
                    verbose=verbose,
                ),
            )
        results = tuner.fit()
    statuses = trial_statuses(results, experiment)
    rows = [_row(result, statuses.get(result.path, "?"), spec) for result in results]
    rows.sort(key=lambda r: r["trial"])
    best = best_config(rows)
    interrupted = any(r["status"] not in ("TERMINATED", "ERROR") for r in rows)
    report_dir = out_dir / "report"
    with atomic_directory(report_dir) as tmp:
        write_report(tmp, spec, rows, best, experiment, interrupted)
    return SweepResult(rows, best, report_dir, experiment, interrupted)


def _trial_name(trial: Any) -> str:
    """`trial_<id>` (Tune's default names the wrapped function: `sweep_trial_{}_<id>`)."""
    return f"trial_{trial.trial_id}"


def _scheduler(spec: SweepSpec) -> Any:
    """Tune's scheduler: FIFO (None) or ASHA over the periodic evaluations."""
    if spec.scheduler != "asha":
        return None
    from ray.tune.schedulers import ASHAScheduler

    return ASHAScheduler(
        time_attr="training_iteration",  # one iteration = one periodic evaluation
        max_t=spec.max_evaluations(),
        grace_period=min(spec.grace_period, spec.max_evaluations()),
        reduction_factor=spec.reduction_factor,
    )


def _row(result: Any, status: str, spec: SweepSpec) -> dict[str, Any]:
    """One trial as plain data: its searched values, seed, scores and error."""
    config = result.config
    values = trial_values(config)
    params = {
        key: values[key.split(".")[0]][key.split(".", 1)[1]] for key in sorted(spec.searched())
    }
    df = result.metrics_dataframe
    curve: list[tuple[float, float]] = []
    if df is not None and "score" in df:
        curve = [
            (float(s), float(v))
            for s, v in zip(df["global_step"], df["score"], strict=True)
            if not math.isnan(v)
        ]
    metrics = result.metrics or {}
    best_i = max(range(len(curve)), key=lambda i: curve[i][1]) if curve else None
    return {
        "trial": str(metrics.get("trial_id") or Path(result.path).name),
        "status": "ERROR" if result.error is not None else status,
        "seed": config["seed"],
        "params": params,
        "evaluations": len(curve),
        "best_score": None if best_i is None else curve[best_i][1],
        "best_at_step": None if best_i is None else int(curve[best_i][0]),
        "last_score": curve[-1][1] if curve else None,
        "lap_completion_rate": metrics.get("lap_completion_rate"),
        "global_step": int(curve[-1][0]) if curve else 0,
        "run_dir": metrics.get("run_dir"),
        "curve": curve,
        "error": None if result.error is None else trial_error(result.error),
    }


def best_config(rows: list[dict[str, Any]]) -> dict[str, Any] | None:
    """The searched values whose trials' best scores have the highest mean over seeds."""
    groups: dict[str, list[dict[str, Any]]] = {}
    for row in rows:
        if row["best_score"] is not None:
            groups.setdefault(json.dumps(row["params"], sort_keys=True), []).append(row)
    if not groups:
        return None
    key, members = max(
        groups.items(), key=lambda kv: sum(r["best_score"] for r in kv[1]) / len(kv[1])
    )
    return {
        "params": json.loads(key),
        "mean_best_score": sum(r["best_score"] for r in members) / len(members),
        "seeds": sorted(r["seed"] for r in members),
        "trials": [r["trial"] for r in members],
    }


def write_report(
    tmp: Path,
    spec: SweepSpec,
    rows: list[dict[str, Any]],
    best: dict[str, Any] | None,
    experiment: str,
    interrupted: bool,
) -> None:
    """report.md (the trial table and best config), results.json, scores.png into `tmp`."""
    searched = spec.searched()
    record = {
        "sweep": {
            "file": str(spec.path),
            "name": spec.name,
            "algo": spec.algo,
            "profile": spec.profile,
            "seeds": list(spec.seeds),
            "num_samples": spec.num_samples,
            "sample_seed": spec.sample_seed,
            "scheduler": spec.scheduler,
            "train": spec.train,
            "experiment": experiment,
        },
        "searched": {k: {"kind": d.kind, "values": list(d.values)} for k, d in searched.items()},
        "trials": rows,
        "best": best,
        "interrupted": interrupted,
    }
    (tmp / "results.json").write_text(json.dumps(record, indent=2))
    (tmp / "report.md").write_text(_markdown(spec, rows, best, interrupted))
    _plot(rows, tmp / "scores.png")


def _fmt(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def _markdown(
    spec: SweepSpec, rows: list[dict[str, Any]], best: dict[str, Any] | None, interrupted: bool
) -> str:
    keys = sorted(spec.searched())
    head = ["trial", "status", "seed", *keys, "evals", "best score", "last score", "steps"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [r["trial"], r["status"], r["seed"], *(r["params"][k] for k in keys)]
        cells += [r["evaluations"], r["best_score"], r["last_score"], r["global_step"]]
        lines.append("| " + " | ".join(_fmt(c) for c in cells) + " |")
    errors = [f"- {r['trial']}: {r['error']}" for r in rows if r["error"]]
    if best is None:
        best_text = "No trial reported an evaluation."
    else:
        values = ", ".join(f"`{k} = {_fmt(v)}`" for k, v in best["params"].items()) or "(none)"
        best_text = (
            f"Best config: {values}: mean best score {best['mean_best_score']:.4g} over "
            f"seed(s) {', '.join(map(str, best['seeds']))}."
        )
    note = "\n\nThe sweep was interrupted; resume it with `--resume`." if interrupted else ""
    return (
        f"# Sweep `{spec.name}` ({spec.algo}, profile {spec.profile}, scheduler "
        f"{spec.scheduler})\n\nScore: the periodic greedy evaluation's score (lap completion, "
        "then progress), the best of each trial's evaluations.\n\n"
        + "\n".join(lines)
        + "\n\n"
        + best_text
        + ("\n\nFailed trials:\n" + "\n".join(errors) if errors else "")
        + note
        + "\n"
    )


def _plot(rows: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4), dpi=100)
    for r in rows:
        if r["curve"]:
            steps, scores = zip(*r["curve"], strict=True)
            label = f"{r['trial']} (seed {r['seed']})"
            ax.plot(steps, scores, marker="o", markersize=3, label=label)
    ax.set_xlabel("env steps")
    ax.set_ylabel("evaluation score")
    ax.set_title("sweep trials: periodic greedy evaluation")
    if any(r["curve"] for r in rows):
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
