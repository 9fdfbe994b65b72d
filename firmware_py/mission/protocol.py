"""Mission control: the request protocol, the mission state machine and the loop's mailbox.

Three pieces, none of which touches a socket or a clock:

- :func:`parse_request` turns one JSON line into a typed :class:`MissionCommand` or raises
  :class:`RequestError` with a one-line message naming the problem. ``load`` builds its
  trajectory here, on the server's thread: the requested section is parsed into the same typed
  :class:`~ssmp_config.schema.TrajectorySection` as a config's, by the same validation
  (:func:`firmware_py.config.parse_section`), and built with
  :func:`firmware_py.trajectory.make_trajectory`, so a CSV is read and checked before the
  control loop sees anything.
- :class:`Mission` is the pure state machine of the mission (IDLE → LOADED → ACTIVE ⇄ PAUSED):
  given a command and the supervisor state it says whether the request is accepted and what the
  loop must do (:class:`Effect`). A rejected request changes nothing.
- :class:`MissionMailbox` is the thread-safe hand-over between the socket server and the
  control loop: the server posts requests and waits for their replies on its own thread; the
  loop calls :meth:`MissionMailbox.take` once per tick (never blocks), completes each request
  and publishes a :class:`MissionStatus` snapshot, from which the server answers ``status``
  without involving the loop.

Protocol (one JSON object per line, UTF-8, both ways; docs/commands.md)::

    {"verb": "load", "path": "/abs/lap.csv"}            -> {"ok": true, "verb": "load", ...}
    {"verb": "load", "trajectory": {"kind": "circle", "circle": {"radius": 5.0}}}
    {"verb": "start"} {"verb": "pause"} {"verb": "resume"} {"verb": "stop"} {"verb": "reset"}
    {"verb": "status"}
    any request may carry "id" (string or integer), echoed in the reply;
    errors: {"ok": false, "verb": ..., "error": "one line naming the problem"}
"""

from __future__ import annotations

import enum
import json
import math
import threading
from collections import deque
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from firmware_py.config import ConfigError, parse_section
from firmware_py.mission.verbs import VERBS
from firmware_py.trajectory import Trajectory, TrajectoryError, make_trajectory
from ssmp_config.schema import TrajectorySection

LOAD_KEYS = ("path", "trajectory")
LOADABLE_KINDS = ("circle", "square", "figure8", "file")
COMMON_KEYS = ("verb", "id")


class RequestError(ValueError):
    """A request the protocol rejects; the message is one line naming the problem."""


class MissionPhase(enum.StrEnum):
    """Where the mission is: no path, a path loaded, following it, stopped on it."""

    IDLE = "idle"
    LOADED = "loaded"
    ACTIVE = "active"
    PAUSED = "paused"


class Effect(enum.StrEnum):
    """What the control loop must do for an accepted request."""

    NONE = "none"  # status, or nothing to change
    USE_TRAJECTORY = "use_trajectory"  # load: keep Decision.trajectory as the next path
    START = "start"  # follow the loaded path from its start (supervisor.start() if READY)
    PAUSE = "pause"  # controlled stop on the path (PausablePath.pause)
    RESUME = "resume"  # back to the path's speed (PausablePath.resume)
    STOP = "stop"  # controlled stop, mission over; the path stays loaded
    FAULT_RESET = "fault_reset"  # supervisor.reset()


@dataclass(frozen=True)
class MissionCommand:
    """One parsed request. ``trajectory``/``source`` only for ``load``."""

    verb: str
    request_id: str | int | None = None
    trajectory: Trajectory | None = None
    source: str = ""  # what was loaded: the CSV path or the spec's kind


@dataclass(frozen=True)
class Decision:
    """Verdict of :meth:`Mission.apply`: accepted with an effect, or an error (nothing done)."""

    ok: bool
    effect: Effect = Effect.NONE
    error: str = ""
    trajectory: Trajectory | None = None


@dataclass(frozen=True)
class MissionStatus:
    """The snapshot the loop publishes each tick; ``status`` replies with it (JSON, SI units)."""

    t_s: float  # loop time of the snapshot, s
    tick: int
    state: str  # supervisor state: INIT, READY, RUNNING, FAULT, ESTOP, SAFE
    fault_reason: str  # supervisor fault reason (NONE when none)
    mission: str  # MissionPhase value
    trajectory: str  # name of the followed/loaded trajectory ("" if none)
    pose: tuple[float, float, float]  # x m, y m, phi rad, world frame
    path_time_s: float  # reference progress: path time reached (s of the path's own time)
    progress: float | None  # fraction of a finite path done (0..1); None when periodic
    path_speed_ratio: float  # 1 = the path's own speed, 0 = stopped on it
    motion: str = "path"  # ControllerHeartbeat.MotionState: path, following, stopping, holding
    commands_ignored: int = 0  # MotionCommands offered while not RUNNING (or on a mission path)
    commands_clipped: int = 0  # MotionCommands clipped to trajectory.command limits

    def as_json(self) -> dict[str, Any]:
        """A JSON-safe dict (non-finite numbers become null)."""
        return {key: _json_safe(value) for key, value in asdict(self).items()}


def _json_safe(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    return value


# ---------------------------------------------------------------------------------- parsing
def parse_request(line: bytes | str) -> MissionCommand:
    """Parse and validate one request line; :class:`RequestError` names what is wrong."""
    try:
        text = line.decode("utf-8") if isinstance(line, bytes) else line
        data = json.loads(text)
    except UnicodeDecodeError as exc:
        raise RequestError(f"request is not UTF-8 ({exc.reason} at byte {exc.start})") from None
    except json.JSONDecodeError as exc:
        raise RequestError(f"request is not JSON: {exc.msg} at column {exc.colno}") from None
    if not isinstance(data, dict):
        raise RequestError(f"request must be a JSON object, got {type(data).__name__}")
    verb = data.get("verb")
    if not isinstance(verb, str) or verb not in VERBS:
        raise RequestError(f"verb must be one of {', '.join(VERBS)}, got {verb!r}")
    request_id = data.get("id")
    if request_id is not None and (
        isinstance(request_id, bool) or not isinstance(request_id, str | int)
    ):
        raise RequestError(f"id must be a string or an integer, got {request_id!r}")
    allowed = COMMON_KEYS + (LOAD_KEYS if verb == "load" else ())
    for key in data:
        if key not in allowed:
            raise RequestError(f"{verb}: unknown key {key!r} (allowed: {', '.join(allowed)})")
    if verb != "load":
        return MissionCommand(verb, request_id)
    trajectory, source = _load_trajectory(data)
    return MissionCommand(verb, request_id, trajectory, source)


def _load_trajectory(data: Mapping[str, Any]) -> tuple[Trajectory, str]:
    given = [key for key in LOAD_KEYS if key in data]
    if len(given) != 1:
        raise RequestError("load needs exactly one of path (a CSV) or trajectory (a spec)")
    if given[0] == "path":
        path = data["path"]
        if not isinstance(path, str) or not Path(path).is_absolute():
            raise RequestError(f"load.path must be an absolute CSV path, got {path!r}")
        section = TrajectorySection(kind="file", file=path, start_ramp_s=0.0)
        return _built(section), path
    spec = data["trajectory"]
    if not isinstance(spec, Mapping):
        raise RequestError(
            f"load.trajectory must be a trajectory section (a JSON object), got {spec!r}"
        )
    if "kind" not in spec:
        raise RequestError(
            f"load: trajectory.kind is missing; expected one of {', '.join(LOADABLE_KINDS)}"
        )
    if spec["kind"] == "command":
        raise RequestError("load.trajectory: kind command is set in the config, not loaded")
    try:  # a loaded path starts at speed unless the request asks for a start ramp
        section = parse_section(TrajectorySection, {"start_ramp_s": 0.0, **spec}, "trajectory")
    except ConfigError as exc:
        raise RequestError(f"load: {exc}") from None
    return _built(section), section.kind


def _built(section: TrajectorySection) -> Trajectory:
    try:
        return make_trajectory(section)
    except TrajectoryError as exc:
        raise RequestError(f"load: {exc}") from None


# ---------------------------------------------------------------------------- state machine
@dataclass
class Mission:
    """The mission state machine (pure). ``state`` arguments are supervisor state names."""

    phase: MissionPhase = MissionPhase.IDLE
    trajectory: Trajectory | None = None
    source: str = ""

    def apply(self, command: MissionCommand, state: str) -> Decision:
        """Accept or reject ``command`` in supervisor ``state``; a rejection changes nothing."""
        verb = command.verb
        phase = self.phase
        if verb == "status":
            return Decision(True)
        if verb == "reset":
            if state not in ("FAULT", "ESTOP"):
                return _reject(f"reset: nothing to reset, the controller is {state}")
            return Decision(True, Effect.FAULT_RESET)
        if verb == "load":
            if phase in (MissionPhase.ACTIVE, MissionPhase.PAUSED):
                return _reject(f"load: a mission is {phase}; stop it first")
            self.phase = MissionPhase.LOADED
            self.trajectory, self.source = command.trajectory, command.source
            return Decision(True, Effect.USE_TRAJECTORY, trajectory=command.trajectory)
        if verb == "start":
            if phase is not MissionPhase.LOADED:
                return _reject(f"start: needs a loaded path (mission is {phase})")
            if state not in ("READY", "RUNNING"):
                return _reject(f"start: the controller is {state}, not READY or RUNNING")
            self.phase = MissionPhase.ACTIVE
            return Decision(True, Effect.START, trajectory=self.trajectory)
        if verb == "pause":
            if phase is not MissionPhase.ACTIVE:
                return _reject(f"pause: no active mission (mission is {phase})")
            self.phase = MissionPhase.PAUSED
            return Decision(True, Effect.PAUSE)
        if verb == "resume":
            if phase is not MissionPhase.PAUSED:
                return _reject(f"resume: the mission is not paused (mission is {phase})")
            if state != "RUNNING":
                return _reject(f"resume: the controller is {state}, not RUNNING")
            self.phase = MissionPhase.ACTIVE
            return Decision(True, Effect.RESUME)
        if verb == "stop":
            if phase not in (MissionPhase.ACTIVE, MissionPhase.PAUSED):
                return _reject(f"stop: no mission to stop (mission is {phase})")
            self.phase = MissionPhase.LOADED
            return Decision(True, Effect.STOP)
        return _reject(f"unknown verb {verb!r}")

    def controller_left_running(self) -> None:
        """The controller left RUNNING: an active mission becomes paused (resume needs a reset
        and RUNNING again); call it on every such transition."""
        if self.phase is MissionPhase.ACTIVE:
            self.phase = MissionPhase.PAUSED


def _reject(error: str) -> Decision:
    return Decision(False, error=error)


# ---------------------------------------------------------------------------------- mailbox
@dataclass
class MissionRequest:
    """A request in flight between the server thread and the loop.

    Exactly one side claims it (the loop to execute it, the server to give up on it), so a
    request the server has already timed out is never executed late.
    """

    command: MissionCommand
    reply: dict[str, Any] | None = None
    _claim: threading.Lock = field(default_factory=threading.Lock, repr=False)
    _done: threading.Event = field(default_factory=threading.Event, repr=False)

    def claim(self) -> bool:
        """True for the first caller only (never blocks)."""
        return self._claim.acquire(blocking=False)

    def complete(self, decision: Decision, **extra: Any) -> None:
        """The loop's answer: the decision (and JSON-safe extra fields for an ok reply)."""
        reply: dict[str, Any] = {"ok": decision.ok, "verb": self.command.verb}
        if self.command.request_id is not None:
            reply["id"] = self.command.request_id
        if decision.ok:
            reply.update(extra)
        else:
            reply["error"] = decision.error
        self.reply = reply
        self._done.set()

    @property
    def done(self) -> bool:
        return self._done.is_set()


class MissionMailbox:
    """Bounded, thread-safe request queue and the latest published status.

    ``post`` and ``status`` are the server's side; ``take`` and ``publish`` the loop's.
    ``capacity`` bounds the requests waiting for the loop.
    """

    def __init__(self, capacity: int = 16) -> None:
        if capacity < 1:
            raise ValueError(f"mailbox capacity must be >= 1, got {capacity}")
        self.capacity = capacity
        self._queue: deque[MissionRequest] = deque()
        self._post_lock = threading.Lock()  # only posting threads take it, never the loop
        self._status: MissionStatus | None = None

    def post(self, command: MissionCommand) -> MissionRequest | None:
        """Queue ``command`` for the loop; None when the mailbox is full."""
        with self._post_lock:
            if len(self._queue) >= self.capacity:
                return None
            request = MissionRequest(command)
            self._queue.append(request)
            return request

    def take(self, limit: int = 4) -> list[MissionRequest]:
        """Up to ``limit`` requests for the loop, each claimed; never blocks (deque pops are
        atomic). Requests the server already gave up on are dropped."""
        taken: list[MissionRequest] = []
        while len(taken) < limit:
            try:
                request = self._queue.popleft()
            except IndexError:
                break
            if request.claim():
                taken.append(request)
        return taken

    def publish(self, status: MissionStatus) -> None:
        """The loop's snapshot for ``status`` replies (one reference assignment)."""
        self._status = status

    @property
    def status(self) -> MissionStatus | None:
        return self._status

    @property
    def pending(self) -> int:
        return len(self._queue)
