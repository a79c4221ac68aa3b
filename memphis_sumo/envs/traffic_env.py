"""`MemphisTraffic-v0`: the track env's car amid SUMO traffic, through libsumo or traci.

Same observation, actions and reward as `MemphisTrack-v0` (a track-trained policy runs
unchanged); the differences are two stage overrides. `_simulate` predicts the ego's next pose
with our kinematics, pushes it into SUMO (`moveToXY`, keepRoute=2, so SUMO drivers see and
react to the ego), steps SUMO, reads the vehicles around the ego from one context
subscription, and only then runs the fused kernel, so rays and the collision test see the
traffic at the same instant as the ego. `_obstacles` returns those vehicles as (K, 5) pixel
rectangles. A SUMO failure ends the episode (truncated, `info['sumo_error']`); the next
`reset()` restarts SUMO.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces

from memphis_sumo.envs.actions import (
    ACCELERATE,
    BRAKE,
    KEEP,
    LEFT,
    N_ACTIONS,
    RIGHT,
    SPEED_CHANGE_NAMES,
    STEER_SPEED_ACTIONS,
    STRAIGHT,
    action_names,
)
from memphis_sumo.envs.pure_pursuit import PurePursuit
from memphis_sumo.envs.track_env import MemphisTrackEnv, TrackEnvConfig, resolve_config
from memphis_sumo.envs.traffic_config import TrafficConfig
from memphis_sumo.errors import UserError
from memphis_sumo.sim import batch
from memphis_sumo.sim.kinematics import STEER_SIGN, advance, steer_of
from memphis_sumo.sim.rays import EMPTY_OBSTACLES
from memphis_sumo.sumo.backend import (
    CONTEXT_VARS,
    VAR_ANGLE,
    VAR_LENGTH,
    VAR_POSITION,
    VAR_SPEED,
    VAR_WIDTH,
    Backend,
    SumoError,
    sumo_args,
)
from memphis_sumo.sumo.warm_states import start_warmed_up

log = logging.getLogger(__name__)

EGO_ID = "ego"
FASTER = 3  # speed-action set only: accelerate by speed_delta_mps, keep the heading
SLOWER = 4  # speed-action set only: brake by speed_delta_mps, keep the heading
SPEED_ACTION_NAMES = ("LEFT", "RIGHT", "STRAIGHT", "FASTER", "SLOWER")
# the 'speed' set's lane follower: pure pursuit on the route's lane centreline, smoothed over
# LANE_SMOOTH_M, aiming LANE_LOOKAHEAD_M + LANE_LOOKAHEAD_S * speed ahead (farther when faster)
LANE_SMOOTH_M = 2.0
LANE_LOOKAHEAD_M = 2.0
LANE_LOOKAHEAD_S = 0.3
SIGNAL_STOP = {"r": 1.0, "R": 1.0, "y": 0.5, "Y": 0.5, "u": 0.5}  # the rest: go / no signal
FULL_TURN_SPEED_MPS = 2.0  # below this speed the yaw rate shrinks with it (speed control)
ROUTE_LAPS = 2  # laps of the ego's route ahead; one more is added as each lap is done
_SPAWN_ATTEMPTS = 12  # blocked spawns: wait for traffic a few times, then random poses
_SPAWN_WAIT_STEPS = 5
# the kinematics' own step, run as plain Python for the one ego (a numba call from Python
# costs more than its arithmetic), with the steering signs as Python floats
_advance = advance.py_func
_STEER = tuple(float(v) for v in STEER_SIGN)


def net_has_signals(net_file: Path) -> bool:
    """Whether a SUMO net defines any traffic light (a <tlLogic> element)."""
    return b"<tlLogic" in Path(net_file).read_bytes()


class MemphisTrafficEnv(MemphisTrackEnv):
    """The ray-sensor car in SUMO traffic, from resolved configs: SUMO's net and routes, the
    [traffic] config, and the track env's config (`memphis_sumo.scenario.make_env` builds one
    from a scenario file). `overrides` are TrackEnvConfig fields."""

    def __init__(
        self,
        net_file: str | Path,
        routes_file: str | Path | None,
        traffic: TrafficConfig,
        config: TrackEnvConfig | None = None,
        render_mode: str | None = None,
        track: Any = None,
        **overrides: Any,
    ) -> None:
        try:
            traffic.validate()
        except ValueError as exc:
            raise UserError(f"traffic: {exc}") from None
        if traffic.max_steps is not None:
            overrides.setdefault("max_steps", traffic.max_steps)
        config = resolve_config(config, overrides)
        if config.speed_control:
            raise UserError(
                "[env] speed_control: in traffic the speed is SUMO's too; use [traffic] "
                "action_set = 'steer+speed'"
            )
        if traffic.reward_progress_per_m is not None:  # paid by the kernel, per metre
            crash = (
                config.reward_crash
                if traffic.reward_collision is None
                else traffic.reward_collision
            )
            config = dataclasses.replace(
                config,
                reward_step=0.0,
                reward_progress_per_m=traffic.reward_progress_per_m,
                reward_crash=crash,
            )
        if traffic.timeout_s is not None:  # the time-out is a step limit
            steps = max(1, math.ceil(traffic.timeout_s / config.dt_s - 1e-9))
            config = dataclasses.replace(config, max_steps=steps)
        self.net_file = Path(net_file)
        self.routes_file = Path(routes_file) if routes_file else None
        if not self.net_file.is_file():
            raise UserError(f"{self.net_file}: SUMO net file not found")
        if self.routes_file is not None and not self.routes_file.is_file():
            raise UserError(f"{self.routes_file}: SUMO routes file not found")
        super().__init__(config=config, render_mode=render_mode, track=track)

        self.traffic = traffic
        self.backend = Backend(traffic.backend, gui=traffic.gui)
        if traffic.speed_actions:
            self.action_space = spaces.Discrete(len(SPEED_ACTION_NAMES))
        self._speed_control = traffic.speed_control
        self._lane_follower: PurePursuit | None = None
        if traffic.action_set == "steer+speed":
            self.action_space = spaces.Discrete(STEER_SPEED_ACTIONS)
        elif traffic.action_set == "speed":  # the env steers: the paper's signed yaw steps
            self.action_space = spaces.Discrete(len(SPEED_CHANGE_NAMES))
            self._lane_follower = PurePursuit(
                self.track.circuit, config.speed_mps, config.yaw_rate_deg_s,
                smooth_m=LANE_SMOOTH_M,
            )  # fmt: skip
            self.world.kernel_params[batch.P_STEER_LEVELS] = 0
        base = config.obs_layout.size
        n_obs = (
            base
            + int(traffic.observe_speed)
            + 2 * int(traffic.observe_signal)
            + 2 * int(traffic.observe_leader)
        )
        if n_obs != base:
            self.observation_space = spaces.Box(0.0, 1.0, (n_obs,), dtype=np.float32)
        if traffic.signals_required and not net_has_signals(self.net_file):
            raise UserError(
                f"{self.net_file}: [traffic] observe_signal / end_on_red need traffic lights, "
                "and this net has none"
            )
        self._route_mode = traffic.ego_route
        self._move = self.backend.move_on_route if traffic.ego_route else self.backend.move
        self._change = KEEP  # the speed change of the action being stepped
        self._accel_mps2, self._decel_mps2, self._vtype_max_mps = 2.6, 4.5, 55.0  # SUMO's
        self._speed_limit_mps: float | None = None  # the lane's, for the ego (route mode)
        self._edge_s: np.ndarray | None = None  # where each circuit edge starts on it [m]
        self._signal: tuple | None = None  # next signal: (tls id, link, distance m, state)
        self._leader: tuple[float, float] | None = None  # vehicle ahead: (gap m, speed m/s)
        self._violation = False
        self.red_light_violations = 0
        self._ttc_s = math.inf
        self._sumo_colliding: tuple[str, ...] = ()
        self.speed_mps = config.speed_mps
        w = self.world
        self._base_step_px = float(w.kernel_params[batch.P_STEP_PX])
        self._yaw_step_rad = float(w.kernel_params[batch.P_YAW_STEP_RAD])
        self._steer_levels = int(w.kernel_params[batch.P_STEER_LEVELS])  # > 0: "rate" steering
        # raster origin (m), scale and the car's half length (px) as Python floats, read
        # every step (cheaper than numpy scalars)
        self._x_min_m = float(w.x_min_m)
        self._y_max_m = float(w.y_max_m)
        self._m_per_px = float(w.m_per_px)
        self._half_length_px = float(w.kernel_params[batch.P_HALF_LENGTH_PX])
        self._obstacles_px = EMPTY_OBSTACLES
        self._obstacle_ids: list[str] = []
        self._ego_in_sumo = False
        self._restart_needed = True
        self._sumo_error: str | None = None
        self._reset_seed: int | None = None
        self._running = 0
        self._teleports = 0
        self.max_running = 0
        self.sumo_restarts = 0

    # -- SUMO lifecycle ---------------------------------------------------------------------
    def start_traffic(self, seed: int, check_collisions: bool = True) -> None:
        """Start SUMO at the end of the warm-up of `seed` without the ego (for the SUMO-driver
        baseline, `experiments.sumo_driver`); the next reset restarts SUMO for the ego."""
        self._start_sumo(seed, check_collisions)
        self._restart_needed = True

    def _start_sumo(self, seed: int, check_collisions: bool | None = None) -> None:
        """Fresh SUMO run at the end of the warm-up (no ego yet); the ego is inserted next.

        The warmed-up traffic comes from a saved SUMO state (`sumo.warm_states`), so every
        run with this seed starts from the very same state, on either backend, and the
        warm-up is simulated once per seed rather than once per episode.
        """
        args = sumo_args(
            str(self.net_file),
            str(self.routes_file) if self.routes_file else None,
            step_length_s=self.config.dt_s,
            seed=seed,
        )
        if check_collisions is None:
            check_collisions = self.traffic.sumo_collisions
        if check_collisions:  # SUMO's own collision check, as a cross-check
            args[args.index("--collision.action") + 1] = "warn"
            args += ["--collision.check-junctions", "true", "--collision.mingap-factor", "0"]
        warm_steps = int(round(self.traffic.warmup_s / self.config.dt_s))
        start_warmed_up(self.backend, args, warm_steps)
        self.sumo_restarts += 1
        self._ego_in_sumo = False
        self._teleports = 0
        self._running = self.backend.running_count()
        self.max_running = max(self.max_running, self._running)

    def _needs_restart(self) -> bool:
        if self._restart_needed or not self.backend.is_running or self.traffic.restart_each_episode:
            return True
        if self._reset_seed is not None:
            return True  # reset(seed=...) promises a reproducible episode: fresh traffic
        end = self.traffic.duration_s
        return end is not None and self.backend.time_s() >= end - 1.0

    def _ego_front_m(self, x_px: float, y_px: float, h: float) -> tuple[float, float, float]:
        """SUMO pose of the ego: front-bumper centre (m) and SUMO angle (deg clockwise from N)."""
        x0, y0, m_per_px, half = self._x_min_m, self._y_max_m, self._m_per_px, self._half_length_px
        fx = x0 + (x_px + half * math.cos(h)) * m_per_px
        fy = y0 - (y_px - half * math.sin(h)) * m_per_px
        return fx, fy, 90.0 - math.degrees(h)

    def _on_reset(self, options: dict[str, Any]) -> None:
        self._obstacles_px = EMPTY_OBSTACLES
        self._obstacle_ids = []
        self._sumo_error = None
        self.speed_mps = self.config.speed_mps
        self.world.kernel_params[batch.P_STEP_PX] = self._base_step_px
        self.world.kernel_params[batch.P_YAW_STEP_RAD] = self._yaw_step_rad
        self._change = KEEP
        if self._lane_follower is not None:
            self._lane_follower.reset()
        self._signal = None
        self._leader = None
        self._violation = False
        self.red_light_violations = 0
        self._ttc_s = math.inf
        self._sumo_colliding = ()
        x, y, h = self.pose_px()
        fx, fy, angle = self._ego_front_m(x, y, h)
        try:
            if self._needs_restart():
                if self._reset_seed is not None:  # reproducible: the same seed, the same traffic
                    seed = int(self._reset_seed)
                else:
                    seed = self.traffic.sumo_seed + self.sumo_restarts
                self._start_sumo(seed)
                self._restart_needed = False
            self._running = self.backend.running_count()  # re-synced each episode
            if self._ego_in_sumo and EGO_ID not in self.backend.vehicle_ids():
                log.warning("the ego left the SUMO simulation between episodes; re-inserting it")
                self._ego_in_sumo = False
            if self._route_mode:  # a fresh route from where the ego spawns, every episode
                self._add_routed_ego(x, y, fx, fy, angle)
            elif not self._ego_in_sumo:
                self.backend.add_ego(
                    EGO_ID,
                    fx,
                    fy,
                    angle,
                    length_m=self.config.car_length_m,
                    width_m=self.config.car_width_m,
                )
                self.backend.subscribe_context(EGO_ID, self.traffic.context_radius_m)
                self._ego_in_sumo = True
            else:
                self.backend.move(EGO_ID, fx, fy, angle)
        except SumoError as exc:
            # quiet: `reset` retries once, then raises this error as its one line
            self._fail(exc, level=logging.DEBUG)

    def _add_routed_ego(self, x_px: float, y_px: float, fx: float, fy: float, angle: float):
        """Insert the ego on the circuit's edges from the one it spawns on, for enough laps."""
        be, circuit = self.backend, self.track.circuit
        edges = list(circuit.edges)
        if self._edge_s is None:
            starts = np.array(be.lane_starts(edges), dtype=np.float64)
            self._edge_s = circuit.project(starts[:, 0], starts[:, 1])[0]
        s_now = float(circuit.project(self._x_min_m + x_px * self._m_per_px,
                                      self._y_max_m - y_px * self._m_per_px)[0])  # fmt: skip
        before = np.flatnonzero(self._edge_s <= s_now)
        k = int(before[np.argmax(self._edge_s[before])] if len(before) else np.argmax(self._edge_s))
        route = (edges[k:] + edges[:k]) * ROUTE_LAPS  # extended lap by lap while driving
        c, radius = self.config, self.traffic.context_radius_m
        limits = be.add_ego(
            EGO_ID, fx, fy, angle, length_m=c.car_length_m, width_m=c.car_width_m,
            route_edges=route,
        )  # fmt: skip
        self._accel_mps2, self._decel_mps2, self._vtype_max_mps = limits
        be.subscribe_context_vars(EGO_ID, radius, (*CONTEXT_VARS, VAR_SPEED))
        be.subscribe_ego_state(EGO_ID)
        self._speed_limit_mps = None
        self._ego_in_sumo = True

    def _fail(self, exc: BaseException, level: int = logging.ERROR) -> None:
        """Record a SUMO failure: the episode ends, the next reset restarts SUMO."""
        self._sumo_error = str(exc)
        self._restart_needed = True
        self._ego_in_sumo = False
        log.log(level, "SUMO error, ending the episode (next reset restarts SUMO): %s", exc)
        try:
            self.backend.close()
        except Exception:  # pragma: no cover - close already swallows and kills
            pass

    # -- gymnasium API ----------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Spawn (as on the track) amid the traffic; a spawn on top of a SUMO vehicle waits for
        the traffic to move on, then tries random poses on the circuit."""
        self._reset_seed = seed
        options = dict(options or {})
        obs, info = super().reset(seed=seed, options=options)
        self._reset_seed = None
        for attempt in range(1, _SPAWN_ATTEMPTS):
            if self._sumo_error is not None or not self._spawn_blocked(info):
                break
            if attempt < _SPAWN_ATTEMPTS // 2:
                self._idle_sumo(_SPAWN_WAIT_STEPS)
            else:
                options["pose_m"] = self.world.spawn_poses_m(1, self.np_random, True)[0]
            obs, info = super().reset(options=options)
        if self._sumo_error is not None:  # SUMO failed while starting: one fresh try, then stop
            first = self._sumo_error
            self._reset_seed = seed
            obs, info = super().reset(seed=seed, options=options)
            self._reset_seed = None
            if self._sumo_error is not None:
                raise SumoError(f"SUMO cannot start this scenario: {first}")
        return obs, info

    def _spawn_blocked(self, info: dict[str, Any]) -> bool:
        """A collision at the spawn, or a SUMO vehicle closer than spawn_clearance_m."""
        if info["collision_type"] is not None:
            return True
        obstacles = self._obstacles_px
        if not len(obstacles):
            return False
        x, y, _ = self.pose_px()
        reach = self.world.kernel_params[batch.P_HALF_LENGTH_PX] + obstacles[:, 3]
        reach = reach + self.traffic.spawn_clearance_m / self.world.m_per_px
        gaps = np.hypot(obstacles[:, 0] - x, obstacles[:, 1] - y)
        return bool((gaps < reach).any())

    def _idle_sumo(self, steps: int) -> None:
        """Let the traffic move on while the ego stands still at its pose (re-pushed every
        step: a SUMO vehicle left alone would drive on by itself and leave its route)."""
        fx, fy, angle = self._ego_front_m(*self.pose_px())
        try:
            for _ in range(steps):
                self._move(EGO_ID, fx, fy, angle)
                self.backend.step()
                departed, arrived, teleports = self.backend.step_counts()
                self._running += departed - arrived
                self._teleports += teleports
        except SumoError as exc:
            self._fail(exc)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = int(action)
        if self._lane_follower is not None:
            if not 0 <= a < len(SPEED_CHANGE_NAMES):
                raise ValueError(f"action: expected 0..2 (KEEP, ACCELERATE, BRAKE), got {a}")
            self._change = a
            return super().step(STRAIGHT)  # _simulate replaces it by the lane follower's
        if self._speed_control:
            if not 0 <= a < STEER_SPEED_ACTIONS:
                raise ValueError(f"action: expected {action_names(STEER_SPEED_ACTIONS)}, got {a}")
            self._change = a // N_ACTIONS
            return super().step(a % N_ACTIONS)
        if self.traffic.speed_actions and a in (FASTER, SLOWER):
            delta = self.traffic.speed_delta_mps * (1.0 if a == FASTER else -1.0)
            self.speed_mps = min(
                self.traffic.max_speed_mps, max(self.traffic.min_speed_mps, self.speed_mps + delta)
            )
            self.world.kernel_params[batch.P_STEP_PX] = (
                self.speed_mps * self.config.dt_s / self.world.m_per_px
            )
            a = STRAIGHT
        elif not 0 <= a < N_ACTIONS:
            names = SPEED_ACTION_NAMES if self.traffic.speed_actions else SPEED_ACTION_NAMES[:3]
            raise ValueError(f"action: expected 0..{len(names) - 1} ({', '.join(names)}), got {a}")
        return super().step(a)

    def close(self) -> None:
        """Close SUMO (no process left behind) and the renderer."""
        self.backend.close()
        self._ego_in_sumo = False
        self._restart_needed = True
        super().close()

    # -- stages -----------------------------------------------------------------------------
    def _obstacles(self) -> np.ndarray:
        return self._obstacles_px

    def _simulate(self, action: int) -> None:
        """Predict the ego pose, push it to SUMO, step SUMO, read traffic, then the kernel."""
        w = self.world
        if self._speed_control:
            self._apply_speed_change()
        if self._lane_follower is not None:
            action = self._follow_lane()
        if self._sumo_error is None:
            s = w.state[0].tolist()  # Python floats: the pure-Python `advance` below is then
            p = w.kernel_params  # cheaper than a numba dispatch for one car
            steer = _STEER[action]
            if self._steer_levels > 0:  # "rate" steering: the level the kernel moves to
                steer = steer_of.py_func(steer, int(w.istate[0, batch.STEER]), self._steer_levels)[
                    0
                ]
            nx, ny, nh = _advance(
                s[batch.X], s[batch.Y], s[batch.H], steer,
                float(p[batch.P_STEP_PX]), float(p[batch.P_YAW_STEP_RAD]),
            )  # fmt: skip
            try:
                # a vanished ego fails here (or in the step, through its context
                # subscription) with "Vehicle 'ego' is not known": a SumoError either way
                be = self.backend
                self._move(EGO_ID, *self._ego_front_m(nx, ny, nh))
                be.step()
                context = be.context(EGO_ID)
                self._read_traffic(context)
                if self._route_mode:  # its next signal, lane limit, leader and TTC
                    self._read_ego_state(context)
                    self._read_leader(context)
                if self.traffic.sumo_collisions:
                    self._sumo_colliding = be.colliding_ids()
                departed, arrived, teleports = be.step_counts()
                self._running += departed - arrived
                self._teleports += teleports
                if self._running > self.max_running:
                    self.max_running = self._running
            except SumoError as exc:
                self._fail(exc)
                self._obstacles_px = EMPTY_OBSTACLES
                self._obstacle_ids = []
        w.actions[0] = action
        w.step(w.actions, self._obstacles_px)
        if w.state[0, batch.PROGRESS] >= 1.0:
            self.lap_completed = True

    def _apply_speed_change(self) -> None:
        """The action's speed change within [0, min(vType max, lane limit)]. The step follows
        the speed; the yaw rate is the config's (so the turning radius grows with speed: slow
        down for the corners) down to FULL_TURN_SPEED_MPS, then shrinks with the speed (no
        turning on the spot)."""
        dt = self.config.dt_s
        v = self.speed_mps
        if self._change == ACCELERATE:
            v += self._accel_mps2 * dt
        elif self._change == BRAKE:
            v -= self._decel_mps2 * dt
        top = self._vtype_max_mps
        if self._speed_limit_mps is not None and self._speed_limit_mps < top:
            top = self._speed_limit_mps
        v = min(max(v, 0.0), top)
        self.speed_mps = v
        p = self.world.kernel_params
        p[batch.P_STEP_PX] = v * dt / self._m_per_px
        p[batch.P_YAW_STEP_RAD] = self._yaw_step_rad * min(1.0, v / FULL_TURN_SPEED_MPS)

    def _follow_lane(self) -> int:
        """The 'speed' set's steering for this step: pure pursuit's yaw change toward the lane
        centreline ahead, capped by the car's yaw rate at this speed, as LEFT / RIGHT with the
        step's yaw change set to it (STRAIGHT when none)."""
        w, follower = self.world, self._lane_follower
        x, y, h = w.state[0, batch.X], w.state[0, batch.Y], w.state[0, batch.H]
        v = self.speed_mps
        follower.speed_mps = v
        follower.lookahead_m = LANE_LOOKAHEAD_M + LANE_LOOKAHEAD_S * v
        turn = (
            follower.wanted_yaw_rate(
                self._x_min_m + float(x) * self._m_per_px,
                self._y_max_m - float(y) * self._m_per_px,
                float(h),
            )
            * self.config.dt_s
        )
        cap = float(w.kernel_params[batch.P_YAW_STEP_RAD])  # the car's, at this speed
        turn = min(max(turn, -cap), cap)
        w.kernel_params[batch.P_YAW_STEP_RAD] = abs(turn)
        return LEFT if turn > 0.0 else RIGHT if turn < 0.0 else STRAIGHT

    def _read_ego_state(self, context: dict[str, dict[int, Any]]) -> None:
        """The routed ego's next signal (a red one passed this step is a violation) and its
        lane's speed limit."""
        signals, allowed, route_index = self.backend.ego_state(EGO_ID)
        if allowed is not None and allowed > 0:
            self._speed_limit_mps = float(allowed)
        lap = len(self.track.circuit.edges)
        if route_index >= lap * (ROUTE_LAPS - 1):
            self.backend.extend_route(EGO_ID, lap)
        first = signals[0] if signals else None
        prev = self._signal
        self._violation = False
        moved_m = self.speed_mps * self.config.dt_s
        if prev is not None and (first is None or (first[0], first[1]) != (prev[0], prev[1])):
            # the previous next signal is gone: its stop line was crossed this step, on the
            # state it showed when the step began
            if prev[3] in "rR" and prev[2] <= moved_m + 1.0:
                self._violation = True
                self.red_light_violations += 1
        self._signal = first

    def _read_leader(self, context: dict[str, dict[int, Any]]) -> None:
        """The vehicle ahead on the route within leader_range_m (SUMO's leader; its speed from
        the context) and the time to collision with it: gap / closing speed, inf when it does
        not close in (the car-following TTC, as SUMO's SSM device measures it for a leader)."""
        found = self.backend.leader(EGO_ID, self.traffic.leader_range_m)
        if found is None or found[1] > self.traffic.leader_range_m:  # SUMO may look further
            self._leader = None
            self._ttc_s = math.inf
            return
        vid, gap_m = found
        speed = float(context.get(vid, {}).get(VAR_SPEED, 0.0))
        self._leader = (gap_m, speed)
        closing = self.speed_mps - speed
        self._ttc_s = max(gap_m, 0.0) / closing if closing > 1e-6 else math.inf

    def _observe(self) -> np.ndarray:
        obs = self.world.obs[0]
        t = self.traffic
        if not (t.observe_speed or t.observe_signal or t.observe_leader):
            return obs.copy()
        extra = []
        if t.observe_speed:
            extra.append(min(self.speed_mps / t.speed_norm_mps, 1.0))
        if t.observe_signal:
            sig = self._signal
            if sig is not None and sig[2] <= t.signal_range_m:
                extra += [SIGNAL_STOP.get(sig[3], 0.0), max(sig[2], 0.0) / t.signal_range_m]
            else:
                extra += [0.0, 1.0]
        if t.observe_leader:
            lead = self._leader
            if lead is None:
                extra += [1.0, 0.0]
            else:
                extra += [
                    min(max(lead[0], 0.0) / t.leader_range_m, 1.0),
                    min(lead[1] / t.speed_norm_mps, 1.0),
                ]
        return np.concatenate([obs, np.asarray(extra, dtype=np.float32)])

    def _reward(self) -> float:
        """The track env's reward (with [traffic] reward_progress_per_m: progress in metres
        along the route plus the collision penalty, set up in __init__); a red-light violation
        adds reward_red_light, closing in on a vehicle ahead (TTC under ttc_margin_s) a share
        of reward_ttc."""
        reward = super()._reward()
        t = self.traffic
        if self._violation:
            reward += t.reward_red_light
        if t.reward_ttc and self._ttc_s < t.ttc_margin_s:
            reward += t.reward_ttc * (1.0 - self._ttc_s / t.ttc_margin_s)
        return reward

    def _read_traffic(self, context: dict[str, dict[int, Any]]) -> None:
        """SUMO vehicles (front-bumper position, angle, size) -> (K, 5) pixel rectangles.

        A plain loop: K is a handful of vehicles, where numpy's per-call overhead would cost
        more than the arithmetic.
        """
        x0, y0 = self._x_min_m, self._y_max_m
        inv = 1.0 / self._m_per_px
        ids: list[str] = []
        rows: list[tuple[float, float, float, float, float]] = []
        for vid, o in context.items():
            if vid == EGO_ID:
                continue
            fx, fy = o[VAR_POSITION]
            h = math.radians(90.0 - o[VAR_ANGLE])
            cos_h, sin_h = math.cos(h), math.sin(h)
            half = 0.5 * o[VAR_LENGTH]
            half_width = 0.5 * o[VAR_WIDTH]
            ids.append(vid)
            rows.append((
                (fx - half * cos_h - x0) * inv,
                (y0 - fy + half * sin_h) * inv,
                h,
                half * inv,
                half_width * inv,
            ))  # fmt: skip
        self._obstacle_ids = ids
        self._obstacles_px = np.array(rows, dtype=np.float64) if rows else EMPTY_OBSTACLES

    def _terminated(self) -> bool:
        if self._sumo_error is not None:
            return False
        return super()._terminated() or (self.traffic.end_on_red and self._violation)

    def _truncated(self) -> bool:
        return self._sumo_error is not None or super()._truncated()

    def _info(self) -> dict[str, Any]:
        info = super()._info()
        hit = info.get("hit_obstacle", -1)
        vehicle = None
        oncoming = False
        if info["collision_type"] == "vehicle" and 0 <= hit < len(self._obstacle_ids):
            vehicle = self._obstacle_ids[hit]
            # head-on-ish: the vehicle hit was heading more than 90 deg away from the ego
            oncoming = math.cos(self._obstacles_px[hit, 2] - info["heading_rad"]) < 0.0
        info.update(
            collision_vehicle=vehicle,
            collision_oncoming=oncoming,
            vehicles_nearby=len(self._obstacle_ids),
            sumo_running=self._running,
            sumo_teleported=self._teleports,
            sumo_error=self._sumo_error is not None,
            sumo_error_message=self._sumo_error,
            speed_mps=self.speed_mps,
            backend=self.backend.name,
            red_light_violation=self._violation,
            red_light_violations=self.red_light_violations,
            signal_state=self._signal[3] if self._signal is not None else None,
            signal_distance_m=self._signal[2] if self._signal is not None else math.inf,
            leader_gap_m=self._leader[0] if self._leader is not None else math.inf,
            speed_limit_mps=self._speed_limit_mps,
            ttc_s=self._ttc_s,
            sumo_colliding=self._sumo_colliding,
        )
        return info

    def _caption(self) -> str:
        return f"{super()._caption()}  vehicles near {len(self._obstacle_ids)}  running {self._running}"
