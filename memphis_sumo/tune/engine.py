"""`compare --engine ray`: the compare runs as Ray Tune trials, side by side, one CPU each.

`run_specs_on_ray(specs, run)` calls `run(spec)` for every spec in its own trial (the very
function the sequential path calls, `experiments.compare.run_one`), and returns once all
finished; a failed run is reported by name, and Ctrl-C stops them (compare again resumes).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from memphis_sumo.errors import ToolError


def _trial(config: dict[str, Any], specs: dict[str, Any], run: Callable[[Any], dict]) -> None:
    """The Tune trial: one run spec, picked by name from the (fixed) table of all of them."""
    from ray import tune

    summary = run(specs[config["run"]])
    tune.report({"lap_completion_rate": float(summary["lap_completion_rate"])})


def run_specs_on_ray(
    specs: list[Any],
    run: Callable[[Any], dict[str, Any]],
    storage: Path,
    address: str | None = None,
    num_cpus: int | None = None,
    print_status: Callable[[str], None] = print,
) -> None:
    """Run `run(spec)` for every spec as a trial (one CPU each); specs need a `name`.

    Raises ToolError naming each failed run (after the others finished): compare needs all.
    """
    import time

    from ray import tune

    from memphis_sumo.tune.runner import ray_session, trial_error, trial_statuses

    by_name = {s.name: s for s in specs}
    storage = Path(storage).resolve()
    tuner_name = f"compare-{time.strftime('%Y%m%d-%H%M%S')}"
    with ray_session(address, num_cpus) as cpus:
        print_status(f"[compare] engine ray: {len(specs)} runs as trials on {cpus:g} CPUs")
        tuner = tune.Tuner(
            tune.with_resources(tune.with_parameters(_trial, specs=by_name, run=run), {"cpu": 1}),
            param_space={"run": tune.grid_search(list(by_name))},
            run_config=tune.RunConfig(
                name=tuner_name,
                storage_path=str(storage),
                failure_config=tune.FailureConfig(max_failures=0),
                verbose=0,
            ),
        )
        results = tuner.fit()
    statuses = trial_statuses(results, f"{storage}/{tuner_name}")
    failed = [
        f"{result.config['run']}: {trial_error(result.error)}"
        for result in results
        if result.error is not None
    ]
    if not failed and any(statuses.get(r.path) != "TERMINATED" for r in results):
        raise KeyboardInterrupt  # Ctrl-C: Tune stopped the trials; compare again resumes them
    if failed:
        raise ToolError(f"compare --engine ray: {len(failed)} run(s) failed: {'; '.join(failed)}")
