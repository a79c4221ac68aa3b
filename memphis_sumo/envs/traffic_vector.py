"""Traffic envs in worker processes, one SUMO each (libsumo holds one simulation per process),
that survive a worker's death.

gymnasium's AsyncVectorEnv dies with its first dead worker (a killed libsumo process ends the
whole training run in a multiprocessing traceback). Here a worker that is gone (its pipe
broke, or its process exited) is started again: its episode ends (truncated, with
`info['worker_restarted']`, reward 0 and the last observation it sent, so the stored
transition bootstraps from where it was) and the fresh worker's reset observation is what the
next step returns for it, as gymnasium's next-step autoreset does. Errors raised inside an env
are not deaths: they are re-raised here, as AsyncVectorEnv does.

Per step, one message each way per worker: a worker whose episode ends resets its env at once,
unasked, and queues the reset's answer behind the step's, so the next-step autoreset costs no
round trip and the reset runs while the parent batches, acts and learns (`step_async` /
`step_wait` let it learn while the workers step, too).

A worker waits for its next command by polling for up to `spin_s` (yielding its core to any
other runnable process between polls) before it blocks, and the parent polls for the answers
where a core is left for it: on this VM a process that slept runs its next SUMO step much
slower. Polling stepped 1.3-1.6x as many env steps/s as blocking at once for one worker and
1.1-1.3x for two (`scripts/bench_traffic_train.py`, random actions, 2 vCPUs).

With `local_first` (what `make_traffic_vector_env` builds) env 0 runs in the parent, stepped
between sending the workers their actions and collecting their answers: two envs on two cores
are one worker and the parent's own env, not two workers and a parent waiting on them. That
stepped 1.45x as many env steps/s as one env in-process and 1.33x as many as two workers
(2026-12-21, same bench).
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import os
import time
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector.utils import batch_space

log = logging.getLogger(__name__)

_DEAD = (EOFError, BrokenPipeError, ConnectionResetError, OSError)
_CLOSE_TIMEOUT_S = 10.0
WORKER_SPIN_S = 0.002  # longer than the parent's work between two steps (acting, learning)


class WorkerError(RuntimeError):
    """An exception raised inside a worker's env (its type and message)."""


def _receive(remote: Any, spin_s: float) -> Any:
    """`remote.recv()`, once a message is there or `spin_s` has passed polling for one (with
    `sched_yield` between polls, so a runnable parent gets the core; a polling process still
    keeps a sibling vCPU busy, which costs a SUMO step beside it some speed)."""
    if spin_s > 0.0:
        deadline = time.perf_counter() + spin_s
        while not remote.poll() and time.perf_counter() < deadline:
            os.sched_yield()
    return remote.recv()


def _worker(remote: Any, env_fn: Callable[[], gym.Env], spin_s: float) -> None:
    """The worker's loop: build the env, then answer (command, data) messages; a step that ends
    the episode is followed by the reset's answer, unasked (next-step autoreset)."""
    env = None
    try:
        env = env_fn()
        while True:
            cmd, data = _receive(remote, spin_s)
            try:
                if cmd == "step":
                    result = env.step(data)
                    remote.send(("ok", result))
                    if result[2] or result[3]:
                        remote.send(("ok", env.reset()))
                elif cmd == "reset":
                    remote.send(("ok", env.reset(**data)))
                elif cmd == "spaces":
                    layout = env.metadata.get("obs_layout")
                    remote.send(("ok", (env.observation_space, env.action_space, layout)))
                elif cmd == "close":
                    break
            except Exception as exc:  # an env error: report it, the parent raises
                remote.send(("error", f"{type(exc).__name__}: {exc}"))
    except (KeyboardInterrupt, EOFError):
        pass
    finally:
        if env is not None:
            env.close()
        remote.close()


class RestartingVectorEnv(gym.vector.VectorEnv):
    """`len(env_fns)` envs, each in its own 'spawn' worker process; a dead worker is restarted
    (`restarts` counts them) and its episode ends. Next-step autoreset, infos batched as
    gymnasium's vector envs do (`key` and `_key` arrays). `spin_s`: how long a worker polls
    for its next command before it blocks (0: it blocks at once).

    `local_first`: env 0 runs in this process instead, stepped while the workers step theirs,
    so N envs keep N cores busy with N - 1 workers, and one env's steps pay no round trip
    (`worker_pids` lists the workers only; env 0 is not restarted: it fails as an in-process
    env does)."""

    metadata = {"autoreset_mode": gym.vector.AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        env_fns: Sequence[Callable[[], gym.Env]],
        context: str = "spawn",
        spin_s: float = WORKER_SPIN_S,
        local_first: bool = False,
    ) -> None:
        self.env_fns = list(env_fns)
        self.spin_s = float(spin_s)
        self.num_envs = len(self.env_fns)
        self._workers = range(1 if local_first else 0, self.num_envs)
        # the parent polls for answers too where a core is left for it (a worker fewer than
        # cores: 1 worker on 2 cores, with or without an env of its own); beside as many
        # polling workers as cores it would take theirs
        self._parent_spin_s = self.spin_s if len(self._workers) < (os.cpu_count() or 1) else 0.0
        self._ctx = mp.get_context(context)
        self._procs: list[Any] = [None] * self.num_envs
        self._remotes: list[Any] = [None] * self.num_envs
        for i in self._workers:
            self._start(i)
        self._local = self.env_fns[0]() if local_first else None  # while the workers start
        if self._local is not None:
            local = self._local
            spaces = (local.observation_space, local.action_space, local.metadata.get("obs_layout"))
        else:
            spaces = self._call(0, "spaces", None)
        self.single_observation_space, self.single_action_space, layout = spaces
        self.metadata = {**self.metadata, "obs_layout": layout}
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._autoreset = np.zeros(self.num_envs, dtype=bool)
        self._pending: list[tuple[np.ndarray, dict[str, Any]] | None] = [None] * self.num_envs
        self._last_obs: list[np.ndarray | None] = [None] * self.num_envs
        self._queued = np.zeros(self.num_envs, dtype=bool)  # an unasked reset answer is due
        self._sent = np.zeros(self.num_envs, dtype=bool)
        self._restarted = np.zeros(self.num_envs, dtype=bool)
        self._results: list[Any] = [None] * self.num_envs
        self._actions = np.zeros(self.num_envs, dtype=np.int64)  # step_async's, for env 0
        self.restarts = 0
        self.closed = False

    # -- workers ------------------------------------------------------------------------------
    def worker_pids(self) -> list[int]:
        return [self._procs[i].pid for i in self._workers]

    def _start(self, i: int) -> None:
        parent, child = self._ctx.Pipe()
        proc = self._ctx.Process(
            target=_worker, args=(child, self.env_fns[i], self.spin_s), daemon=True
        )
        proc.start()
        child.close()
        self._procs[i], self._remotes[i] = proc, parent

    def _restart(self, i: int) -> tuple[np.ndarray, dict[str, Any]]:
        """Replace dead worker i and reset its env: the fresh reset's (obs, info)."""
        self.restarts += 1
        old = self._procs[i]
        try:
            self._remotes[i].close()
        except OSError:  # pragma: no cover - already broken
            pass
        old.join(timeout=1.0)
        log.warning(
            "traffic worker %d (pid %s) died (exit code %s); restarting it, its episode ends",
            i, old.pid, old.exitcode,
        )  # fmt: skip
        self._start(i)
        self._queued[i] = False
        return self._call(i, "reset", {})

    def _send(self, i: int, cmd: str, data: Any) -> bool:
        try:
            self._remotes[i].send((cmd, data))
            return True
        except _DEAD:
            return False

    def _recv(self, i: int) -> tuple[bool, Any]:
        try:
            status, payload = _receive(self._remotes[i], self._parent_spin_s)
        except _DEAD:
            return False, None
        if status == "error":
            raise WorkerError(f"traffic worker {i}: {payload}")
        return True, payload

    def _call(self, i: int, cmd: str, data: Any) -> Any:
        """One command to worker i and its answer (a fresh worker may not die: that raises)."""
        if self._send(i, cmd, data):
            alive, payload = self._recv(i)
            if alive:
                return payload
        raise WorkerError(
            f"traffic worker {i} died while starting (exit code {self._procs[i].exitcode})"
        )

    # -- gymnasium API --------------------------------------------------------------------------
    def reset(
        self, *, seed: int | Sequence[int | None] | None = None, options: dict | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        seeds = (
            [None if seed is None else seed + i for i in range(self.num_envs)]
            if seed is None or isinstance(seed, int)
            else list(seed)
        )
        answers: list[tuple[np.ndarray, dict[str, Any]] | None] = [None] * self.num_envs
        for i in self._workers:
            if self._queued[i]:  # the unasked autoreset's answer: superseded by this reset
                self._queued[i] = False
                try:
                    alive = self._recv(i)[0]
                except WorkerError:  # that reset failed; this one is tried afresh
                    alive = True
                if not alive:
                    answers[i] = self._restart(i)
                    continue
            data = {"seed": seeds[i], "options": options}
            if not self._send(i, "reset", data):
                answers[i] = self._restart(i)
        if self._local is not None:  # while the workers reset theirs
            answers[0] = self._local.reset(seed=seeds[0], options=options)
        for i in self._workers:
            if answers[i] is None:
                alive, answer = self._recv(i)
                answers[i] = answer if alive else self._restart(i)
        self._autoreset[:] = False
        self._pending = [None] * self.num_envs
        return self._batch_reset(answers)

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        self.step_async(actions)
        return self.step_wait()

    def step_async(self, actions: np.ndarray) -> None:
        """Send each worker its action (a worker whose episode ended is resetting already:
        nothing to send); `step_wait` collects the answers."""
        actions = np.asarray(actions)
        self._actions = actions
        self._sent[:] = False
        self._restarted[:] = False
        results = self._results = [None] * self.num_envs
        for i in self._workers:
            if self._autoreset[i] and self._pending[i] is not None:
                obs, info = self._pending[i]  # a restarted worker's fresh reset
                self._pending[i] = None
                results[i] = (obs, 0.0, False, False, info)
            elif self._autoreset[i] and self._queued[i]:
                self._sent[i] = True  # its reset's answer is queued
            elif self._autoreset[i]:
                self._sent[i] = self._send(i, "reset", {})
            else:
                self._sent[i] = self._send(
                    i, "step", actions[i].item() if actions.ndim else actions
                )
            if results[i] is None and not self._sent[i]:
                self._restarted[i] = True

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """The answers to `step_async`'s actions, batched (a dead worker restarted); env 0
        steps here first when it is local."""
        results, restarted = self._results, self._restarted
        if self._local is not None:
            results[0] = self._step_local(self._actions)
        self._queued[:] = False
        for i in self._workers:
            if self._sent[i]:
                alive, answer = self._recv(i)
                if not alive:
                    restarted[i] = True
                elif self._autoreset[i]:
                    results[i] = (answer[0], 0.0, False, False, answer[1])
                else:
                    results[i] = answer
                    self._queued[i] = bool(answer[2] or answer[3])  # it resets unasked
            if restarted[i] and self._autoreset[i]:  # died between episodes: the reset
                obs, info = self._restart(i)
                results[i] = (obs, 0.0, False, False, {**info, "worker_restarted": True})
            elif restarted[i]:  # died mid-episode: the episode ends where it was
                self._pending[i] = self._restart(i)
                last = self._last_obs[i]
                obs = last if last is not None else self._pending[i][0]
                results[i] = (obs, 0.0, False, True, {"worker_restarted": True})
        obs = np.stack([r[0] for r in results])
        rewards = np.array([r[1] for r in results], dtype=np.float64)
        terminated = np.array([r[2] for r in results], dtype=bool)
        truncated = np.array([r[3] for r in results], dtype=bool)
        infos = self._batch_infos([r[4] for r in results])
        self._last_obs = [r[0] for r in results]
        self._autoreset = terminated | truncated
        self._results = [None] * self.num_envs
        return obs, rewards, terminated, truncated, infos

    def _step_local(self, actions: np.ndarray) -> tuple[Any, ...]:
        """Env 0's step in this process (next-step autoreset: the reset, where its episode
        ended last step)."""
        if self._autoreset[0]:
            obs, info = self._local.reset()
            return obs, 0.0, False, False, info
        return self._local.step(actions[0].item() if actions.ndim else actions)

    def _batch_infos(self, infos: list[dict[str, Any]]) -> dict[str, Any]:
        """gymnasium's batched infos (`key` and `_key` arrays, of `VectorEnv._add_info`'s
        types), a key at a time where every env reports the same flat keys in the same order,
        as the traffic env does: for 2 envs (30 keys) `_add_info` env by env took 76-113 us a
        step here and this 45-58 us, on the parent's side of every step."""
        keys = list(infos[0])
        if "final_obs" in infos[0] or any(list(info) != keys for info in infos[1:]):
            return self._add_infos(infos)
        batched: dict[str, Any] = {}
        reported = np.ones(len(infos), dtype=np.bool_)  # copied per key: np.ones costs ~3 us
        columns = zip(*(info.values() for info in infos), strict=True)  # one tuple per key
        for key, column in zip(keys, columns, strict=True):
            kind = type(column[0])  # the first env's type decides, as in _add_info
            if kind in (int, float, bool) or issubclass(kind, np.number):
                batched[key] = np.array(column, dtype=kind)
            elif kind is dict or kind is np.ndarray:
                return self._add_infos(infos)
            else:  # None, str, tuple...: an object array, element by element
                array = np.empty(len(column), dtype=object)
                for i, value in enumerate(column):
                    array[i] = value
                batched[key] = array
            batched["_" + key] = reported.copy()
        return batched

    def _add_infos(self, infos: list[dict[str, Any]]) -> dict[str, Any]:
        batched: dict[str, Any] = {}
        for i, info in enumerate(infos):
            batched = self._add_info(batched, info, i)
        return batched

    def _batch_reset(self, answers) -> tuple[np.ndarray, dict[str, Any]]:
        infos = self._batch_infos([info for _, info in answers])
        self._last_obs = [obs for obs, _ in answers]
        return np.stack([a[0] for a in answers]), infos

    def close_extras(self, **kwargs: Any) -> None:
        """Ask every worker to close its env (SUMO with it), then make sure it is gone."""
        for i in self._workers:
            self._send(i, "close", None)
        if self._local is not None:
            self._local.close()
        for i in self._workers:
            proc, remote = self._procs[i], self._remotes[i]
            proc.join(timeout=_CLOSE_TIMEOUT_S)
            if proc.is_alive():  # pragma: no cover - a worker stuck in SUMO
                proc.terminate()
                proc.join(timeout=1.0)
            remote.close()
