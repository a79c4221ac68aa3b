"""One interface over SUMO's two control APIs: libsumo (in-process) and traci (socket, sumo-gui).

The traffic env talks to SUMO only through `Backend`, so switching API is a constructor
argument. Both modules are imported lazily (never when `memphis_sumo` is imported). Every SUMO
failure (a TraCI exception, a lost connection, a dead sumo process) surfaces as `SumoError`.
libsumo runs one simulation per process: a second concurrent libsumo Backend in the same
process falls back to traci with a warning (or is refused with `fallback_to_traci=False`);
for parallel libsumo envs use subprocesses (`envs.traffic_vector`).
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import io
import itertools
import logging
import os
import signal
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal

from memphis_sumo.errors import ToolError, UserError
from memphis_sumo.sumo import locate

log = logging.getLogger(__name__)

BackendName = Literal["libsumo", "traci"]
BACKENDS: tuple[str, ...] = ("libsumo", "traci")

# TraCI variable ids (stable across SUMO versions; see traci/constants.py).
VAR_POSITION = 0x42
VAR_ANGLE = 0x43
VAR_LENGTH = 0x44
VAR_WIDTH = 0x4D
VAR_ROAD_ID = 0x50
VAR_DEPARTED_VEHICLES_NUMBER = 0x73
VAR_ARRIVED_VEHICLES_NUMBER = 0x79
VAR_TELEPORT_STARTING_VEHICLES_NUMBER = 0x75
STEP_COUNT_VARS = (
    VAR_DEPARTED_VEHICLES_NUMBER,
    VAR_ARRIVED_VEHICLES_NUMBER,
    VAR_TELEPORT_STARTING_VEHICLES_NUMBER,
)
CMD_GET_VEHICLE_VARIABLE = 0xA4
CONTEXT_VARS = (VAR_POSITION, VAR_ANGLE, VAR_LENGTH, VAR_WIDTH)

_labels = itertools.count()
_libsumo_owner: Backend | None = None


class SumoError(ToolError):
    """SUMO failed while running: a TraCI error, a lost connection or a vanished vehicle."""


def check_backend_name(name: str, where: str = "backend") -> BackendName:
    """`name` if it is 'libsumo' or 'traci', else a UserError naming `where`."""
    if name not in BACKENDS:
        raise UserError(f"{where}: expected 'libsumo' or 'traci', got {name!r}")
    return name  # type: ignore[return-value]


def _import_libsumo() -> Any:
    # libsumo's __init__ points SUMO_HOME at the sumo_data wheel when it is unset; set the real
    # installation first so `locate` keeps finding tools/.
    os.environ.setdefault("SUMO_HOME", str(locate.sumo_home()))
    import libsumo

    return libsumo


def _import_traci() -> Any:
    os.environ.setdefault("SUMO_HOME", str(locate.sumo_home()))
    import traci

    return traci


class Backend:
    """A SUMO simulation driven through libsumo or traci; one instance owns one connection.

    `start(args)` launches SUMO with command-line `args` (without the binary); the domain
    methods below are the few calls the traffic env needs, each raising `SumoError` on failure.
    """

    def __init__(
        self, name: str = "libsumo", gui: bool = False, fallback_to_traci: bool = True
    ) -> None:
        self.name: BackendName = check_backend_name(name)
        self.requested = self.name
        self.fallback_to_traci = fallback_to_traci
        if gui and self.name != "traci":
            raise UserError("gui: sumo-gui needs backend 'traci' (libsumo has no GUI)")
        self.gui = gui
        self._api: Any = None  # libsumo module or traci Connection
        self._errors: tuple[type[BaseException], ...] = ()
        self._process: subprocess.Popen | None = None
        self._stderr: Any = None  # traci: the temp file sumo's stderr goes to
        self.label: str | None = None

    # --- lifecycle -----------------------------------------------------------------------

    @property
    def is_running(self) -> bool:
        return self._api is not None

    @property
    def pid(self) -> int | None:
        """The sumo process id under traci (None under libsumo: SUMO runs in this process)."""
        return self._process.pid if self._process is not None else None

    def start(self, args: Sequence[str]) -> None:
        """Start SUMO with `args` (e.g. ['-n', net, '-r', routes, ...]); closes a running one."""
        self.close()
        binary = str(locate.binary("sumo-gui" if self.gui else "sumo"))
        cmd = [binary, *map(str, args)]
        if self.gui:  # run without waiting for the play button; close with the connection
            cmd += ["--start", "true", "--quit-on-end", "true"]
        if self.name == "libsumo" and _libsumo_owner is not None and _libsumo_owner is not self:
            if not self.fallback_to_traci:
                raise SumoError(
                    "libsumo runs one simulation per process and another env holds it; "
                    "use backend 'traci' or run the envs in subprocesses"
                )
            log.warning(
                "libsumo runs one simulation per process and another env holds it: "
                "this env uses traci instead (same results, slower)"
            )
            self.name = "traci"
        try:
            self._start(cmd)
        except SumoError as exc:  # one line naming the input files SUMO refused
            self.close()
            raise SumoError(f"sumo failed to start on {_input_files(args)}: {exc}") from None
        log.debug("started %s (%s): %s", self.name, self.label or "in-process", " ".join(cmd))

    def _start(self, cmd: list[str]) -> None:
        global _libsumo_owner
        if self.name == "libsumo":
            libsumo = _import_libsumo()
            self._errors = (libsumo.TraCIException, libsumo.FatalTraCIError)
            try:
                libsumo.start(cmd)
            except self._errors as exc:
                raise SumoError(_one_line(str(exc))) from None
            _libsumo_owner = self
            self._api = libsumo
        else:
            traci = _import_traci()
            self._errors = (traci.TraCIException, traci.FatalTraCIError, OSError)
            self.label = f"memphis-{os.getpid()}-{next(_labels)}"
            self._api = self._start_traci(traci, cmd)
            self._process = getattr(self._api, "_process", None)
            # the per-step counts then arrive with each step's answer: no round trips
            with self._guard("simulation.subscribe"):
                self._api.simulation.subscribe(list(STEP_COUNT_VARS))

    def _start_traci(self, traci: Any, cmd: list[str]) -> Any:
        """Launch sumo on a free port and connect, polling every 50 ms (traci.start waits a
        whole second before its first retry, which dominated every restart)."""
        for _attempt in range(3):  # a port taken between choosing and binding: try another
            port = traci.getFreeSocketPort()
            self._close_stderr()
            self._stderr = tempfile.TemporaryFile()  # sumo's errors, for our one-line message
            process = spawn_sumo([*cmd, "--remote-port", str(port)], stderr=self._stderr)
            try:
                # traci prints " Retrying in ... seconds" while sumo boots: keep stdout clean
                with contextlib.redirect_stdout(io.StringIO()):
                    return traci.connect(
                        port, numRetries=600, proc=process, waitBetweenRetries=0.05,
                        label=self.label,
                    )  # fmt: skip
            except self._errors as exc:
                exited = process.poll() is not None  # sumo itself failed: no point retrying
                if not exited:
                    process.kill()
                process.wait()
                _forget_traci_label(self.label or "")
                if exited:
                    raise SumoError(
                        f"sumo exited with code {process.returncode}: {self._sumo_error_line()}"
                    ) from None
                error = exc
        raise SumoError(f"sumo failed to start: {error}")

    def close(self) -> None:
        """Close the connection and make sure no sumo process is left behind; idempotent."""
        global _libsumo_owner
        api, self._api = self._api, None
        if api is None:
            self._close_stderr()
            return
        try:
            api.close()
        except Exception as exc:  # a crashed sumo cannot be closed politely
            log.debug("closing %s raised %s", self.name, exc)
            if self.name == "traci" and self.label is not None:
                _forget_traci_label(self.label)
        if self.name == "libsumo":
            _libsumo_owner = None
        if self._process is not None:
            if self._process.poll() is None:
                self._process.kill()
            self._process.wait()
            self._process = None
        self._close_stderr()

    def _close_stderr(self) -> None:
        if self._stderr is not None:
            self._stderr.close()
            self._stderr = None

    def _sumo_error_line(self) -> str:
        """The first 'Error:' line (with its continuation) sumo wrote, or its last line."""
        if self._stderr is None:
            return "no error output"
        self._stderr.seek(0)
        lines = self._stderr.read(1 << 16).decode(errors="replace").splitlines()
        for i, line in enumerate(lines):
            if line.startswith("Error"):
                more = [ln for ln in lines[i + 1 : i + 3] if ln.startswith(" ")]
                return _one_line(" ".join([line, *more]))
        tail = [ln for ln in lines if ln.strip()]
        return _one_line(tail[-1]) if tail else "no error output"

    def __del__(self) -> None:  # pragma: no cover - best effort on garbage collection
        try:
            self.close()
        except Exception:
            pass

    # --- simulation ----------------------------------------------------------------------

    def _guard(self, what: str, subject: str = "") -> _Guard:
        """`with self._guard("call", id):` turns the API's errors into one `SumoError` naming
        the call (and whether sumo died): the one place every domain method fails through."""
        return _Guard(self, what, subject)

    def _fail(self, what: str, exc: BaseException) -> SumoError:
        if self._process is not None and self._errors and not isinstance(exc, self._errors[0]):
            # a lost connection (not a refused call): sumo is exiting; let it finish, so the
            # message carries its own error line
            with contextlib.suppress(subprocess.TimeoutExpired):
                self._process.wait(timeout=1.0)
        if self._process is not None and self._process.poll() is not None:
            return SumoError(
                f"sumo exited with code {self._process.returncode} ({what}: "
                f"{self._sumo_error_line()})"
            )
        return SumoError(_one_line(f"{what}: {exc}"))

    def step(self) -> None:
        """Advance SUMO by one step."""
        with self._guard("simulationStep"):
            self._api.simulationStep()

    def time_s(self) -> float:
        with self._guard("getTime"):
            return float(self._api.simulation.getTime())

    def running_count(self) -> int:
        """Vehicles currently on the road (the ego included if it is in)."""
        with self._guard("vehicle.getIDCount"):
            return int(self._api.vehicle.getIDCount())

    def step_counts(self) -> tuple[int, int, int]:
        """(departed, arrived, teleports started) in the last step: cheap running totals."""
        with self._guard("step counts"):
            if self.name == "libsumo":
                sim = self._api.simulation
                return (
                    sim.getDepartedNumber(),
                    sim.getArrivedNumber(),
                    sim.getStartingTeleportNumber(),
                )
            r = self._api.simulation.getSubscriptionResults()
            return tuple(int(r.get(v, 0)) for v in STEP_COUNT_VARS)  # type: ignore[return-value]

    def save_state(self, path: str) -> None:
        with self._guard("saveState"):
            self._api.simulation.saveState(path)

    def road_at(self, x_m: float, y_m: float) -> str:
        """The id of the edge nearest to SUMO x/y (for the ego's first route)."""
        with self._guard("convertRoad"):
            edge, _pos, _lane = self._api.simulation.convertRoad(x_m, y_m, False, "passenger")
        return str(edge)

    # --- the ego -------------------------------------------------------------------------

    def add_ego(
        self,
        ego_id: str,
        x_m: float,
        y_m: float,
        angle_deg: float,
        *,
        length_m: float,
        width_m: float,
        route_edges: Sequence[str] | None = None,
        color: tuple[int, int, int, int] = (255, 40, 40, 255),
        base_type: str = "DEFAULT_VEHTYPE",
    ) -> tuple[float, float, float]:
        """Insert a vehicle of its own vType `<ego_id>_type` at a pose; SUMO never drives it
        (speed and lane-change modes 0: no safety checks), the env moves it every step.

        With `route_edges` it replaces an ego already in and gets that route, so SUMO's junction
        logic sees where it goes (SUMO issue #6140) and `getNextTLS` reports its signals; it is
        then moved with `move_on_route`. Without, a one-edge route where it stands, moved with
        `move`. Returns its vType's (accel, decel, max speed) in m/s^2 and m/s.
        """
        api = self._api
        type_id = f"{ego_id}_type"
        with self._guard("inserting", ego_id):
            if type_id not in api.vehicletype.getIDList():
                api.vehicletype.copy(base_type, type_id)
                api.vehicletype.setLength(type_id, length_m)
                api.vehicletype.setWidth(type_id, width_m)
                api.vehicletype.setColor(type_id, color)
                api.vehicletype.setVehicleClass(type_id, "passenger")
            if route_edges is None:
                route_id, keep_route = f"{ego_id}_route", 2
                if route_id not in api.route.getIDList():
                    api.route.add(route_id, [self.road_at(x_m, y_m)])
            else:
                route_id, keep_route = f"{ego_id}_route_{next(_labels)}", 3
                if ego_id in api.vehicle.getIDList():
                    api.vehicle.remove(ego_id)
                api.route.add(route_id, list(route_edges))
            api.vehicle.add(ego_id, route_id, typeID=type_id, depart="now")
            api.vehicle.setSpeedMode(ego_id, 0)
            api.vehicle.setLaneChangeMode(ego_id, 0)
            if route_edges is not None:
                api.vehicle.setSpeedFactor(ego_id, 1.0)
            api.vehicle.moveToXY(ego_id, "", -1, x_m, y_m, angle_deg, keep_route)
            vt = api.vehicletype
            return (vt.getAccel(type_id), vt.getDecel(type_id), vt.getMaxSpeed(type_id))

    def remove(self, vehicle_id: str) -> None:
        with self._guard("removing", vehicle_id):
            self._api.vehicle.remove(vehicle_id)

    def move(self, vehicle_id: str, x_m: float, y_m: float, angle_deg: float) -> None:
        """Place a vehicle at SUMO x/y (front bumper centre) with SUMO angle (deg, cw from N)."""
        with self._guard("moveToXY", vehicle_id):
            self._api.vehicle.moveToXY(vehicle_id, "", -1, x_m, y_m, angle_deg, 2)

    def subscribe_vehicle(self, vehicle_id: str) -> None:
        """Subscribe to one variable of `vehicle_id` so `is_present` costs no extra call."""
        with self._guard("subscribe", vehicle_id):
            self._api.vehicle.subscribe(vehicle_id, [VAR_ROAD_ID])

    def is_present(self, vehicle_id: str) -> bool:
        """Whether a subscribed vehicle is still in the simulation after the last step."""
        with self._guard("getSubscriptionResults", vehicle_id):
            return bool(self._api.vehicle.getSubscriptionResults(vehicle_id))

    def subscribe_context(self, vehicle_id: str, radius_m: float) -> None:
        """Subscribe to position, angle, length, width of every vehicle within `radius_m`."""
        with self._guard("subscribeContext", vehicle_id):
            self._api.vehicle.subscribeContext(
                vehicle_id, CMD_GET_VEHICLE_VARIABLE, float(radius_m), list(CONTEXT_VARS)
            )

    def context(self, vehicle_id: str) -> dict[str, dict[int, Any]]:
        """{vehicle id: {var: value}} from the context subscription of `vehicle_id`."""
        with self._guard("getContextSubscriptionResults", vehicle_id):
            return self._api.vehicle.getContextSubscriptionResults(vehicle_id) or {}

    def vehicle_ids(self) -> list[str]:
        with self._guard("vehicle.getIDList"):
            return list(self._api.vehicle.getIDList())

    # --- the ego on its route, signals, SUMO's own drivers (issue 12) -------------------

    def move_on_route(self, vehicle_id: str, x_m: float, y_m: float, angle_deg: float) -> None:
        """`move` that keeps the vehicle's route (moveToXY keepRoute=3: mapped onto its route,
        exact position), so a routed ego stays on it."""
        with self._guard(f"moveToXY {vehicle_id}"):
            self._api.vehicle.moveToXY(vehicle_id, "", -1, x_m, y_m, angle_deg, 3)

    def subscribe_ego_state(self, vehicle_id: str) -> None:
        """Subscribe to the vehicle's allowed speed and route index (read by `ego_state`)."""
        with self._guard(f"subscribe {vehicle_id}"):
            self._api.vehicle.subscribe(vehicle_id, [VAR_ALLOWED_SPEED, VAR_ROUTE_INDEX])

    def ego_state(self, vehicle_id: str) -> tuple[tuple, float | None, int]:
        """(next signals [(tls id, link index, distance m, state char)], allowed speed m/s or
        None, route index) after the last step. The signals are one call: libsumo returns
        subscribed next-TLS data as an opaque wrapper."""
        with self._guard(f"ego state of {vehicle_id}"):
            r = self._api.vehicle.getSubscriptionResults(vehicle_id) or {}
            signals = tuple(self._api.vehicle.getNextTLS(vehicle_id))
        return signals, r.get(VAR_ALLOWED_SPEED), int(r.get(VAR_ROUTE_INDEX, 0))

    def leader(self, vehicle_id: str, range_m: float) -> tuple[str, float] | None:
        """The vehicle ahead on `vehicle_id`'s lanes within `range_m` (SUMO's getLeader, which
        follows the route across junctions): (id, gap m from front bumper to its back), or
        None. SUMO's gap leaves out the follower's minGap; it is added back here."""
        with self._guard(f"leader of {vehicle_id}"):
            found = self._api.vehicle.getLeader(vehicle_id, float(range_m))
            if not found or not found[0]:
                return None
            return str(found[0]), float(found[1]) + self._api.vehicle.getMinGap(vehicle_id)

    def extend_route(self, vehicle_id: str, lap_edges: int) -> None:
        """Append the first `lap_edges` edges of the route again (one more lap of a looping
        route) and drop the edges already driven, keeping getNextTLS's look-ahead short."""
        with self._guard(f"extending the route of {vehicle_id}"):
            v = self._api.vehicle
            route = list(v.getRoute(vehicle_id))
            index = v.getRouteIndex(vehicle_id)
            v.setRoute(vehicle_id, route[index:] + route[:lap_edges])

    def subscribe_context_vars(
        self, vehicle_id: str, radius_m: float, variables: Sequence[int]
    ) -> None:
        """`subscribe_context` with a chosen variable list (e.g. CONTEXT_VARS + VAR_SPEED)."""
        with self._guard(f"subscribeContext {vehicle_id}"):
            self._api.vehicle.subscribeContext(
                vehicle_id, CMD_GET_VEHICLE_VARIABLE, float(radius_m), list(variables)
            )

    def lane_starts(self, edges: Sequence[str]) -> list[tuple[float, float]]:
        """The first shape point (m) of each edge's lane 0."""
        with self._guard("lane.getShape"):
            return [tuple(self._api.lane.getShape(f"{e}_0")[0]) for e in edges]

    def add_driver(self, vehicle_id: str, edges: Sequence[str], type_id: str) -> None:
        """A vehicle SUMO's own driver model drives along `edges`, departing now from the
        start of the first edge (the SUMO-driver baseline)."""
        api = self._api
        with self._guard(f"inserting {vehicle_id}"):
            route_id = f"{vehicle_id}_route_{next(_labels)}"
            api.route.add(route_id, list(edges))
            api.vehicle.add(vehicle_id, route_id, typeID=type_id, depart="now", departPos="0",
                            departSpeed="max", departLane="best")  # fmt: skip
            api.vehicle.subscribe(vehicle_id, [VAR_ROUTE_INDEX, VAR_SPEED, VAR_DISTANCE])

    def driver_state(self, vehicle_id: str) -> tuple[int, float, float] | None:
        """(route index, speed m/s, distance driven m) of an `add_driver` vehicle after the
        last step; None when it is not (or no longer) on the road."""
        with self._guard(f"getSubscriptionResults {vehicle_id}"):
            r = self._api.vehicle.getSubscriptionResults(vehicle_id)
        if not r or VAR_ROUTE_INDEX not in r:
            return None
        return int(r[VAR_ROUTE_INDEX]), float(r[VAR_SPEED]), float(r[VAR_DISTANCE])

    def colliding_ids(self) -> tuple[str, ...]:
        """Vehicles SUMO's own collision check flagged in the last step (needs
        --collision.action other than none)."""
        with self._guard("getCollidingVehiclesIDList"):
            return tuple(self._api.simulation.getCollidingVehiclesIDList())

    def traffic_light_count(self) -> int:
        with self._guard("trafficlight.getIDCount"):
            return int(self._api.trafficlight.getIDCount())


class _Guard:
    """The context manager behind `Backend._guard` (a plain class: it wraps every step, and a
    generator-based one costs more; the message is only formatted on failure)."""

    __slots__ = ("backend", "what", "subject")

    def __init__(self, backend: Backend, what: str, subject: str) -> None:
        self.backend, self.what, self.subject = backend, what, subject

    def __enter__(self) -> None:
        return None

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> bool:
        if exc_type is not None and issubclass(exc_type, self.backend._errors):
            what = f"{self.what} {self.subject}" if self.subject else self.what
            raise self.backend._fail(what, exc) from None
        return False


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _input_files(args: Sequence[str]) -> str:
    """'net X, routes Y' from a SUMO command line, for start errors."""
    args = [str(a) for a in args]
    named = []
    for flag, what in (("-n", "net"), ("-r", "routes"), ("--load-state", "state")):
        if flag in args[:-1]:
            named.append(f"{what} {args[args.index(flag) + 1]}")
    return ", ".join(named) or "its command line"


def spawn_sumo(argv: Sequence[str], stderr: Any = None) -> subprocess.Popen:
    """Start a sumo process that dies with this one (Linux: PR_SET_PDEATHSIG). A traci sumo
    waits for its client forever: without this, killing the client while sumo starts left a
    sumo listening on its port for good."""
    kwargs: dict[str, Any] = {
        "stdout": subprocess.DEVNULL,
        "stdin": subprocess.DEVNULL,
        "stderr": stderr,
    }
    prctl = _prctl()
    if prctl is not None:
        parent = os.getpid()

        def die_with_parent() -> None:  # runs in the child between fork and exec
            prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
            if os.getppid() != parent:  # the parent died before prctl took effect
                os._exit(1)

        kwargs["preexec_fn"] = die_with_parent
    return subprocess.Popen(list(argv), **kwargs)


_PR_SET_PDEATHSIG = 1


@functools.cache
def _prctl() -> Any:
    """libc's prctl, resolved in the parent (the child after fork only calls it), or None."""
    if not sys.platform.startswith("linux"):  # pragma: no cover
        return None
    try:
        return ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):  # pragma: no cover
        return None


def live_sumo_pids(marker: str) -> list[int]:
    """Pids of live (non-zombie) processes whose command line mentions `marker` (a /proc scan;
    Linux only, empty elsewhere): how tests check that no sumo is left behind."""
    root = Path("/proc")
    if not root.is_dir():  # pragma: no cover - non-Linux
        return []
    pids = []
    for entry in root.iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes().decode(errors="replace")
            state = (entry / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except (OSError, IndexError):
            continue
        if marker in cmdline and state != "Z":
            pids.append(int(entry.name))
    return pids


def _forget_traci_label(label: str) -> None:
    """Drop a dead traci connection from traci's registry so its label can be reused."""
    try:
        import traci.connection as connection

        connection._connections.pop(label, None)
        if connection._connections.get("") is None:
            connection._connections.pop("", None)
    except Exception:  # pragma: no cover
        pass


def sumo_args(
    net_file: str,
    routes_file: str | None,
    *,
    step_length_s: float,
    seed: int,
    extra: Sequence[str] = (),
) -> list[str]:
    """The SUMO command line the traffic env uses (without the binary).

    Collisions are detected by the env, not SUMO (`--collision.action none`); teleports of
    jammed vehicles stay on with SUMO's default so gridlocks resolve.
    """
    args = [
        "-n", str(net_file),
        "--step-length", f"{step_length_s:g}",
        "--seed", str(int(seed)),
        "--no-step-log", "true",
        "--no-warnings", "true",
        "--collision.action", "none",
        "--duration-log.disable", "true",
        "--xml-validation", "never",
    ]  # fmt: skip
    if routes_file:
        args += ["-r", str(routes_file)]
    return args + list(extra)


# TraCI variable ids of the routed ego, its signals and the SUMO-driver baseline (issue 12)
VAR_SPEED = 0x40
VAR_DISTANCE = 0x84
VAR_ROUTE_INDEX = 0x69
VAR_NEXT_TLS = 0x70
VAR_ALLOWED_SPEED = 0xB7
