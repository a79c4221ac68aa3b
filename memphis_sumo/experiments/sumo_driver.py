"""The anchor baseline: a vehicle driven by SUMO's own driver model around the circuit's
route in the same warmed-up traffic (same seed) as the ego's episodes, with SUMO's collision
check on. Its lap time and mean speed are what a human-like driver achieves there.
"""

from __future__ import annotations

from dataclasses import dataclass

DRIVER_ID = "sumo_driver"
DRIVER_TYPE = "DEFAULT_VEHTYPE"  # SUMO's passenger car (Krauss model, 5 m long)


@dataclass
class SumoDriverLap:
    """One lap of SUMO's driver from the start of the circuit's first edge back to it."""

    seed: int
    lap_completed: bool
    lap_time_s: float | None
    mean_speed_mps: float
    distance_m: float
    collisions: int  # steps in which SUMO's collision check flagged the driver


def run_sumo_driver(env, seed: int, max_time_s: float = 1200.0) -> SumoDriverLap:
    """Drive one lap with SUMO's driver in `env`'s traffic after the warm-up of `seed`.

    `env` is a MemphisTrafficEnv; its SUMO is restarted (the next reset restarts it again).
    """
    edges = list(env.track.circuit.edges)
    env.start_traffic(seed, check_collisions=True)
    be = env.backend
    be.add_driver(DRIVER_ID, [*edges, edges[0]], DRIVER_TYPE)
    dt = env.config.dt_s
    t0: float | None = None
    speeds: list[float] = []
    collisions = 0
    distance = 0.0
    lap_time = None
    for k in range(int(max_time_s / dt)):
        be.step()
        state = be.driver_state(DRIVER_ID)
        if state is None:
            if t0 is not None:
                break  # it left the simulation (teleported to its end or removed)
            continue  # not inserted yet (its first lane is blocked)
        if t0 is None:
            t0 = k * dt
        index, speed, distance = state
        speeds.append(speed)
        if DRIVER_ID in be.colliding_ids():
            collisions += 1
        if index >= len(edges):
            lap_time = (k + 1) * dt - t0
            break
    be.close()
    lap_done = lap_time is not None
    return SumoDriverLap(
        seed=seed,
        lap_completed=lap_done,
        lap_time_s=lap_time,
        mean_speed_mps=sum(speeds) / len(speeds) if speeds else 0.0,
        distance_m=distance,
        collisions=collisions,
    )
