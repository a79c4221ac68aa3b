"""`MemphisTrack-v0`: the paper's ray-sensor car on the rasterised SUMO circuit (gymnasium.Env).

Constant speed, three actions (LEFT, RIGHT, STRAIGHT; memphis_sumo.envs.actions), seven
normalised distance sensors at the front of the car, +5 per step, -20 and the end of the
episode on a collision (the paper's game, the defaults; `steering`, `observe_steer` and
`reward_progress_per_m` make it a street-driving task, see TrackEnvConfig). `step` follows
HighwayEnv's template and every stage is a method a subclass may override (the traffic env
does):

    _simulate(action) -> _observe() -> _reward() -> _terminated() / _truncated() -> _info()

`_obstacles()` returns the other vehicles as oriented rectangles (K, 5) in pixels
(cx_px, cy_px, heading_rad, half_length_px, half_width_px); the track has none. All physics is
one fused numba call (`memphis_sumo.sim.batch.batch_step`) shared with the batched env.

Subclassing (the traffic env): `_on_reset(options)` runs after the car is placed and before
the do-nothing step; `_simulate(action)` must end with `self.world.step(self.world.actions,
obstacles)` (actions[0] = action) and set `self.lap_completed` when progress reaches 1; the
rays and the collision test then see `obstacles`, and `info['collision_type']` ('road' |
'vehicle' | None) and `info['hit_obstacle']` (row of the obstacle hit, -1) say what was hit.
The car's state is `self.world.state[0]` (columns in `memphis_sumo.sim.batch`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import gymnasium
import numpy as np
from gymnasium import spaces

from memphis_sumo.envs.actions import N_ACTIONS, STEER_SPEED_ACTIONS, STRAIGHT, action_names
from memphis_sumo.envs.episode import episode_end, info_floats
from memphis_sumo.envs.observation import ObsLayout
from memphis_sumo.errors import UserError
from memphis_sumo.sim import batch
from memphis_sumo.sim.batch import ROUTE_MAX
from memphis_sumo.sim.rays import EMPTY_OBSTACLES
from memphis_sumo.sim.world import CarParams, CarWorld, SpawnPool
from memphis_sumo.track import RasteriseConfig


@dataclass(frozen=True)
class TrackEnvConfig:
    """Settings of the track env. Defaults make the campus loop drivable at constant speed.

    At 0.5 m/px (the default raster), 8 m/s and 0.2 s steps the car moves 3.2 px a step and a
    ~2.9 km lap is ~1800 steps; 90 deg/s turns it on a 5.1 m radius, tight enough for the
    loop's right-angle junctions inside a ~6.5 m street.
    """

    num_sensors: int = 7  # rays at the front of the car, sensor 0 leftmost
    sensor_spacing_deg: float = 20.0  # angle between neighbouring rays
    max_range_px: float = 1000.0  # sensor range; readings are distance / max_range_px
    speed_mps: float = 8.0  # constant speed
    yaw_rate_deg_s: float = 90.0  # turn rate while LEFT or RIGHT is held
    dt_s: float = 0.2  # simulated time per step
    car_length_m: float = 4.5
    car_width_m: float = 1.8
    max_steps: int = 3000  # truncation limit (steps after the reset's do-nothing step)
    random_spawn: bool = False  # False: the circuit's start pose; True: a random pose on it
    end_on_lap: bool = True  # terminate when a full lap (progress >= 1) is completed
    reward_step: float = 5.0  # per step without collision
    reward_crash: float = -20.0  # on collision (the episode terminates)
    # plus this per metre of progress along the circuit, minus it per metre driven backwards,
    # except on the crash step, which pays reward_crash alone (0: the paper's reward). The
    # paper's +5 a step pays a car that turns round in a wide street as much as one that drives
    # on; a progress reward pays only for the circuit (the traffic env's [traffic]
    # reward_progress_per_m sets it)
    reward_progress_per_m: float = 0.0
    # centreline segments searched each side of the last projection (None: enough to cover
    # twice a step's travel on the circuit's shortest stretch)
    progress_window: int | None = None
    # "paper": each LEFT/RIGHT step turns by yaw_rate_deg_s * dt_s (18 deg), as in the paper.
    # "rate": the yaw rate is a state in steps of yaw_rate_deg_s / steer_levels; LEFT/RIGHT
    # change it one step, STRAIGHT holds it: heading changes as finely as 6 deg a step (3
    # levels), fine enough to follow curved and diagonal streets; full lock in 0.6 s.
    steering: Literal["paper", "rate"] = "paper"
    steer_levels: int = 3  # "rate" steering: yaw-rate levels each side of straight
    # "rate" steering: append the steering level to the rays (envs.observation.steer_feature:
    # 0.5 straight, 0/1 full right/left). A real car knows where its wheel is; without it the
    # rays alone do not say whether the car is turning, and the same reading needs different
    # actions (DQN on the campus loop: laps in 46 of the last 200 episodes of a 3-minute run
    # with the paper's steering, 0 with rate steering unobserved)
    observe_steer: bool = False
    # a route cue per distance: the bearing, relative to the car's heading, of the circuit's
    # point that far ahead along the route (envs.observation.route_feature), as a navigation
    # system would show it; () off (the paper's car). The rays alone cannot tell the street a
    # circuit turns into from a side street at a junction; e.g. (10.0, 25.0)
    route_cue_m: tuple[float, ...] = ()
    # False: the paper's constant speed_mps, 3 actions. True: 9 actions, steer + 3 x speed
    # change (KEEP, ACCELERATE, BRAKE; envs.actions), as the traffic env's "steer+speed"; the
    # car spawns at speed_mps and its speed over max_speed_mps is the last observation column.
    # The yaw rate stays yaw_rate_deg_s, so a slower car turns in a tighter circle: at 8 m/s it
    # needs 8.8 m to turn round in a lane, at 4 m/s 3.7 m (track.bends)
    speed_control: bool = False
    # with speed_control, who changes the speed. "agent": its actions. "route": the env, to the
    # route's curve-speed profile ahead (envs.pure_pursuit.route_speed_profile: slow enough for
    # each bend, braking in time), as a map-based predictive cruise control does; the agent
    # steers (3 actions) and observes the speed. A car whose learner never learns to brake (the
    # "agent" probes) still slows for a hairpin
    speed_by: Literal["agent", "route"] = "agent"
    min_speed_mps: float = 2.0  # > 0: the track has nothing to stop for (no parking a lap away)
    max_speed_mps: float = 8.0
    accel_mps2: float = 2.6  # SUMO's passenger-car defaults
    decel_mps2: float = 4.5
    track: RasteriseConfig | None = None  # raster + circuit to build/load (None: defaults)
    track_dir: Path | None = None  # a rasterised track directory to load instead
    render_view: Literal["full", "follow"] = "full"  # whole circuit, or a window on the car
    render_size_px: int = 720  # longest side of rendered frames
    render_fps: int = 30

    def validate(self) -> None:
        """Raise ValueError naming the first bad field."""
        checks = (
            ("num_sensors", self.num_sensors >= 1, ">= 1"),
            ("sensor_spacing_deg", 0.0 <= self.sensor_spacing_deg <= 180.0, "in [0, 180]"),
            ("max_range_px", self.max_range_px > 0, "> 0"),
            ("speed_mps", self.speed_mps > 0, "> 0"),
            ("yaw_rate_deg_s", self.yaw_rate_deg_s >= 0, ">= 0"),
            ("dt_s", self.dt_s > 0, "> 0"),
            ("car_length_m", self.car_length_m > 0, "> 0"),
            ("car_width_m", self.car_width_m > 0, "> 0"),
            ("max_steps", self.max_steps >= 1, ">= 1"),
            ("progress_window", self.progress_window is None or self.progress_window >= 1, ">= 1"),
            ("steering", self.steering in ("paper", "rate"), "'paper' or 'rate'"),
            ("speed_by", self.speed_by in ("agent", "route"), "'agent' or 'route'"),
            ("steer_levels", self.steer_levels >= 1, ">= 1"),
            ("min_speed_mps", self.min_speed_mps > 0, "> 0"),
            ("max_speed_mps", self.max_speed_mps >= self.min_speed_mps, ">= min_speed_mps"),
            ("accel_mps2", self.accel_mps2 > 0, "> 0"),
            ("decel_mps2", self.decel_mps2 > 0, "> 0"),
            ("render_size_px", self.render_size_px >= 16, ">= 16"),
            ("render_fps", self.render_fps >= 1, ">= 1"),
        )
        for name, ok, expected in checks:
            if not ok:
                raise ValueError(f"{name}: expected {expected}, got {getattr(self, name)!r}")
        if len(self.route_cue_m) > ROUTE_MAX or any(not d > 0 for d in self.route_cue_m):
            raise ValueError(
                f"route_cue_m: expected at most {ROUTE_MAX} distances > 0, got {self.route_cue_m}"
            )
        if self.observe_steer and self.steering != "rate":
            raise ValueError(
                f"observe_steer: needs steering = 'rate' (the paper's car has no steering "
                f"state), got steering = {self.steering!r}"
            )
        if self.speed_control and not self.min_speed_mps <= self.speed_mps <= self.max_speed_mps:
            raise ValueError(
                f"speed_mps: expected within [min_speed_mps, max_speed_mps] = "
                f"[{self.min_speed_mps}, {self.max_speed_mps}] with speed_control, got "
                f"{self.speed_mps}"
            )
        if self.speed_by == "route" and not self.speed_control:
            raise ValueError(
                "speed_by: 'route' needs speed_control = true (a car whose speed can change)"
            )
        if self.render_view not in ("full", "follow"):
            raise ValueError(f"render_view: expected 'full' or 'follow', got {self.render_view!r}")

    @property
    def obs_layout(self) -> ObsLayout:
        """The observation's columns: the rays, the steering level, the route cues, the speed."""
        return ObsLayout(
            self.num_sensors,
            self.steer_levels if self.observe_steer else 0,
            len(self.route_cue_m),
            int(self.speed_control),
        )

    @property
    def n_actions(self) -> int:
        return STEER_SPEED_ACTIONS if self.speed_control and self.speed_by == "agent" else N_ACTIONS

    @property
    def top_speed_mps(self) -> float:
        return self.max_speed_mps if self.speed_control else self.speed_mps

    def u_bend_gap_m(self) -> float:
        """How close two opposite stretches of a circuit may lie for this car to turn from one
        into the other (`track.bends`): its turning circle at its slowest speed."""
        from memphis_sumo.track.bends import min_u_bend_gap_m

        slowest = self.min_speed_mps if self.speed_control else self.speed_mps
        return min_u_bend_gap_m(slowest, self.yaw_rate_deg_s, self.car_width_m)

    def route_speed(self, circuit) -> tuple[np.ndarray, np.ndarray] | None:
        """(s_m, speed_mps) the env keeps the car's speed to on `circuit` with speed_by "route"
        (`pure_pursuit.route_speed_profile`); None where the agent's actions set the speed."""
        if not (self.speed_control and self.speed_by == "route"):
            return None
        from memphis_sumo.envs.pure_pursuit import route_speed_profile

        return route_speed_profile(
            circuit,
            math.radians(self.yaw_rate_deg_s),
            self.max_speed_mps,
            self.min_speed_mps,
            self.decel_mps2,
        )

    def car_params(self) -> CarParams:
        names = {f.name for f in dataclasses.fields(CarParams)}
        return CarParams(**{k: getattr(self, k) for k in names})


def resolve_config(config: TrackEnvConfig | None, overrides: dict[str, Any]) -> TrackEnvConfig:
    """`config` (or the defaults) with keyword overrides applied and validated (UserError)."""
    config = config if config is not None else TrackEnvConfig()
    if overrides:
        fields = {f.name for f in dataclasses.fields(TrackEnvConfig)}
        unknown = sorted(set(overrides) - fields)
        if unknown:
            raise UserError(
                f"TrackEnvConfig: unknown option {unknown[0]!r} (expected one of: "
                f"{', '.join(sorted(fields))})"
            )
        config = dataclasses.replace(config, **overrides)
    try:
        config.validate()
    except ValueError as exc:
        raise UserError(f"TrackEnvConfig: {exc}") from None
    return config


# the shared rules as plain Python for one car (a numba call from Python costs more than them)
_episode_end = episode_end.py_func
_info_floats = info_floats.py_func

_TRACKS: dict[tuple, object] = {}
SPAWN_BATCH = 64  # random spawn poses drawn per call to the circuit


def cached_track(config: TrackEnvConfig):
    """The Track the config names: a rasterised directory, or built/cached from `config.track`.

    Loaded once per process and shared by every env that names the same track (the mask is
    only read), so making many envs is cheap and they share one distance field and cone map.
    """
    from memphis_sumo.track import ensure_track, load_track_dir

    key = (str(config.track_dir), config.track)
    track = _TRACKS.get(key)
    if track is None:
        if config.track_dir is not None:
            track = load_track_dir(Path(config.track_dir))
        else:
            track = ensure_track(config.track)
        _TRACKS[key] = track
    return track


def obs_space(size: int) -> spaces.Box:
    return spaces.Box(0.0, 1.0, (size,), dtype=np.float32)


class MemphisTrackEnv(gymnasium.Env):
    """The paper's 2-D self-driving game on the real campus circuit (see the module docstring)."""

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 30}

    def __init__(
        self,
        config: TrackEnvConfig | None = None,
        render_mode: str | None = None,
        track=None,
        **overrides: Any,
    ) -> None:
        self.config = resolve_config(config, overrides)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise UserError(
                f"render_mode: expected one of {self.metadata['render_modes']}, got {render_mode!r}"
            )
        self.render_mode = render_mode
        self.metadata = {
            **self.metadata,
            "render_fps": self.config.render_fps,
            "obs_layout": self.config.obs_layout,
        }
        self.track = track if track is not None else cached_track(self.config)
        route_speed = self.config.route_speed(self.track.circuit)
        self.world = CarWorld(self.track, self.config.car_params(), 1, route_speed=route_speed)
        self.observation_space = obs_space(self.config.obs_layout.size)
        self.action_space = spaces.Discrete(self.config.n_actions)
        self.steps = 0
        self.lap_completed = False
        self._time_up = False  # set by _terminated with the episode rule
        self._renderer = None
        self.trail_px: list[tuple[float, float]] = []
        self._spawns = SpawnPool(self.world, SPAWN_BATCH)
        c, w = self.config, self.world
        self._info_args = (w.m_per_px, w.x_min_m, w.y_max_m, c.reward_step, c.reward_crash)

    # -- gymnasium API --------------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Spawn on the circuit (options={'pose_m': (x_m, y_m, heading_rad)} to choose), then the
        paper's do-nothing step, whose reading is the first observation."""
        super().reset(seed=seed)
        options = options or {}
        if seed is not None:
            self._spawns.clear()
        if "pose_m" in options:
            pose = np.asarray(options["pose_m"], dtype=np.float64).reshape(1, 3)
        else:
            pose = self._spawns.take(1, self.np_random, self.config.random_spawn)
        self.world.place(0, pose)
        self.lap_completed = False
        self._on_reset(options)
        self._simulate(STRAIGHT)
        self.steps = 0
        self.trail_px = [self._xy_px()] if self.render_mode is not None else []
        obs = self._observe()
        info = self._info()
        if self.render_mode == "human":
            self.render()
        return obs, info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = int(action)
        if not 0 <= a < self.action_space.n:
            raise ValueError(
                f"action: expected {action_names(self.action_space.n)}, got {action!r}"
            )
        self._simulate(a)
        self.steps += 1
        obs = self._observe()
        reward = self._reward()
        terminated = self._terminated()
        truncated = (not terminated) and self._truncated()
        info = self._info()
        if self.render_mode is not None:  # the trail is only for frames
            self.trail_px.append(self._xy_px())
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, truncated, info

    def render(self):
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode")
            return None
        if self._renderer is None:
            from memphis_sumo.envs.render import renderer_for

            self._renderer = renderer_for(self.world, self.config)
        frame = self._renderer.frame(self.render_state())
        if self.render_mode == "human":
            self._renderer.show(frame, caption=self._caption())
            return None
        return frame

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # -- stages (override points) ------------------------------------------------------------
    def _on_reset(self, options: dict[str, Any]) -> None:
        """Hook after the car is placed and before the do-nothing step (no-op on the track)."""

    def _obstacles(self) -> np.ndarray:
        """Other vehicles as float64 (K, 5) rectangles in pixels; the track has none."""
        return EMPTY_OBSTACLES

    def _simulate(self, action: int) -> None:
        """Kinematics, collision, sensors and progress for the ego car: one kernel call."""
        self.world.actions[0] = action
        self.world.step(self.world.actions, self._obstacles())
        if self.world.state[0, batch.PROGRESS] >= 1.0:
            self.lap_completed = True

    def _observe(self) -> np.ndarray:
        return self.world.obs[0].copy()

    def _reward(self) -> float:
        return float(self.world.reward[0])

    def _terminated(self) -> bool:
        """The shared episode rule (`envs.episode.episode_end`); it also decides truncation,
        which `_truncated`, called next in `step`, returns."""
        c = self.config
        code = int(self.world.istate[0, batch.CTYPE])
        terminated, self._time_up = _episode_end(
            code, self.lap_completed, c.end_on_lap, self.steps, c.max_steps
        )
        return terminated

    def _truncated(self) -> bool:
        return self._time_up

    def _info(self) -> dict[str, Any]:
        """The info keys of `memphis_sumo.envs.episode`, by the batched env's own formulas."""
        w = self.world
        x_px, y_px, h, _, progress, dist_px, _ = w.state[0].tolist()
        code = int(w.istate[0, batch.CTYPE])
        progress, distance_m, x_m, y_m, heading, reward_step, reward_crash = _info_floats(
            x_px, y_px, h, progress, dist_px, code, self._info_args
        )
        return {  # INFO_KEYS (a test holds both envs to the same keys), plus the obstacle hit
            "progress": progress,
            "distance_m": distance_m,
            "x_m": x_m,
            "y_m": y_m,
            "heading_rad": heading,
            "reward_step": reward_step,
            "reward_crash": reward_crash,
            "lap_completed": self.lap_completed,
            "collision": code != batch.COLLISION_NONE,
            "collision_code": code,
            "steps": self.steps,
            "collision_type": batch.COLLISION_NAMES[code],
            "hit_obstacle": int(w.istate[0, batch.HIT]),
        }

    # -- for rendering and controllers ------------------------------------------------------
    def _xy_px(self) -> tuple[float, float]:
        s = self.world.state[0]
        return (float(s[batch.X]), float(s[batch.Y]))

    def pose_px(self) -> tuple[float, float, float]:
        """The ego pose in pixels: x_px (column), y_px (row), heading_rad."""
        s = self.world.state[0]
        return float(s[batch.X]), float(s[batch.Y]), float(s[batch.H])

    def render_state(self):
        """What the renderer draws (read-only snapshot of the car, rays, trail, obstacles)."""
        from memphis_sumo.envs.render import car_render_state

        return car_render_state(
            self.world, 0, self.world.distances_px()[0], self.trail_px, self._obstacles()
        )

    def _caption(self) -> str:
        x = self.world.state[0]
        return f"step {self.steps}  progress {x[batch.PROGRESS] * 100:.1f}%"
