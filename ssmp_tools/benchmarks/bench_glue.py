"""Glue benchmark: the per-tick work of a lockstep tick outside the frames, the law and the plant.

A 1 s lockstep run of the shipped config (physical plant) leaves a firmware whose IO, encoder
port, supervisor and trajectory have seen real frames and ticks. On what it leaves, each stage
is timed as the loop (or the simulation harness) calls it once per tick:

* ``supervisor``: :meth:`Supervisor.update` on the tick's :class:`Health` (a copy of the run's
  supervisor, RUNNING, every input fresh: the common tick);
* ``encoder_readings``: the four wheels of the encoder port at the tick's time, as the IO reads
  them (``EncoderPort.columns``: velocities, valid flags, ages);
* ``trajectory``: the reference sample (the ramped circle of the shipped config);
* ``recorder``: one :meth:`RunRecorder.add` row (the run record of a simulation);
* ``truth_log``: one :meth:`TruthLog.record` row (the simulator's ground truth per Sync);
* ``plant_truth``: the physical plant's ``truth()`` after a period;
* ``loop_tick``: :meth:`FirmwareLoop.tick` of the run's loop on an IO that replays the run's
  last measurement and health and a law that returns its last output: the tick's own glue
  with the supervisor, the governor (look-ahead, heading shaper) and the trajectory it calls,
  without frames and law.

CPU time (``time.process_time``), garbage collector off, median per call over ``repeats``
samples of ``loops`` calls, the stages interleaved sample by sample.

Run: ``python -m ssmp_tools.benchmarks.bench_glue`` (or ``ssmp bench glue``).
"""

from __future__ import annotations

import argparse
import copy
import gc
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

from firmware_py.config import load_config, settings_of
from ssmp_tools.simulation import run_simulation

STAGES = (
    "supervisor",
    "encoder_readings",
    "trajectory",
    "recorder",
    "truth_log",
    "plant_truth",
    "loop_tick",
)
SUMMED = STAGES[:-1]  # the loop tick contains the supervisor and the trajectory: not summed


def _per_call_us(call: Callable[[], Any], loops: int) -> float:
    start = time.process_time()
    for _ in range(loops):
        call()
    return (time.process_time() - start) / loops * 1e6


class _ReplayIO:
    """A loop IO that hears nothing new: every tick the same measurement and health."""

    frames_in = 0
    frames_out = 0

    def __init__(self, measurement: Any, health: Any, encoder_time: float | None) -> None:
        self._measurement, self._health = measurement, health
        self.last_encoder_time = encoder_time

    def begin_cycle(self, start: float) -> None:
        pass

    def receive(self, now: float, timeout: float = 0.0, poll_clock: Any = None) -> int:
        return 0

    def receive_until(self, until: float, clock: Any) -> int:
        return 0

    def send_frame(self, name: str, signals: Any) -> None:
        pass

    def measurement(self, now: float) -> Any:
        return self._measurement

    def health(self, now: float, misses: int, non_finite: bool) -> Any:
        return self._health

    def command(self, torques: Any, now: float, enable: bool) -> None:
        pass

    def clear_latched(self) -> None:
        pass

    def close(self) -> None:
        pass


class _ReplayLaw:
    """The loop's controller with its law replaced by the run's last output (its governor
    kept)."""

    def __init__(self, governor: Any, output: Any) -> None:
        self.governor, self._output = governor, output

    def step(self, state: Any, measurement: Any, desired: Any) -> tuple[Any, Any]:
        return state, self._output


def _replayed_tick(state: dict[str, Any]) -> Callable[[], Any]:
    """``loop_tick`` (module doc): the run's loop, one period later at every call."""
    loop = state["loop"]
    loop.io = _ReplayIO(state["measurement"], state["health"], loop.io.last_encoder_time)
    loop.controller = _ReplayLaw(loop.controller.governor, state["output"])
    loop.observer = None
    clock = [state["now"]]
    period = loop.settings.period

    def tick() -> Any:
        clock[0] += period
        return loop.tick(clock[0])

    return tick


def lockstep_state() -> dict[str, Any]:
    """What a 1 s lockstep run of the shipped config (physical plant) leaves, as the stages
    read it: the tick's time ``now`` (s), its ``health``, a copy of the ``supervisor``, the
    ``encoders`` port, the ``trajectory`` and its ``sample_time`` (s), the ``desired`` sample,
    the controller's ``output``, a physical ``plant`` one period after a reset and its
    ``truth``, the ``wheel_radius`` (m), the firmware ``loop`` and its last ``measurement``."""
    from ssmp_tools.simulation import build_plant

    cfg = load_config(overrides={"sim": {"duration_s": 1.0, "plant": "physical"}})
    outcome = run_simulation(cfg)
    loop = outcome.loop
    if loop is None:
        raise RuntimeError("the lockstep run returned no firmware loop")
    io = loop.io
    now = loop.clock.now()
    sample_time = now - (loop.run_started_at or 0.0)
    desired = loop.trajectory.sample(sample_time)
    measurement = io.measurement(now)
    _, output = loop.controller.step(loop._controller_state, measurement, desired)
    plant = build_plant(cfg)
    plant.reset(0.0, 0.0, 0.0, vx=1.0, omega=0.1)
    plant.step(3.0, 4.0, 0.002)
    return {
        "now": now,
        "health": io.health(now, 0, False),
        "supervisor": copy.deepcopy(loop.supervisor),
        "encoders": io.encoders,
        "trajectory": loop.trajectory,
        "sample_time": sample_time,
        "desired": desired,
        "output": output,
        "plant": plant,
        "truth": plant.truth(),
        "wheel_radius": settings_of(cfg).platform.wheel_radius,
        "loop": loop,
        "measurement": measurement,
    }


def stage_calls(state: dict[str, Any] | None = None) -> dict[str, Callable[[], Any]]:
    """One zero-argument call per stage (:data:`STAGES`) on ``state`` (default: a new
    :func:`lockstep_state`)."""
    from sim_bus.truth_log import TruthLog
    from ssmp_tools.recorder import RunRecorder

    state = lockstep_state() if state is None else state
    now, truth, desired, output = state["now"], state["truth"], state["desired"], state["output"]
    supervisor, health = state["supervisor"], state["health"]
    encoders, trajectory, sample_time = (
        state["encoders"],
        state["trajectory"],
        state["sample_time"],
    )
    recorder = RunRecorder(wheel_radius=state["wheel_radius"])
    truth_log = TruthLog(state["wheel_radius"])
    truth_log.limit(4096)
    return {
        "supervisor": lambda: supervisor.update(health),
        "encoder_readings": lambda: encoders.columns(now),
        "trajectory": lambda: trajectory.sample(sample_time),
        "recorder": lambda: recorder.add(now, truth, desired, output),
        "truth_log": lambda: truth_log.record(now, 7, truth, (3.0, 4.0), (1, 1), (0, 0)),
        "plant_truth": state["plant"].truth,
        "loop_tick": _replayed_tick(state),
    }


def run(repeats: int = 200, loops: int = 50) -> dict[str, Any]:
    """Median CPU µs per call of each stage (module doc)."""
    calls = stage_calls()
    samples: dict[str, list[float]] = {name: [] for name in STAGES}
    gc_was_enabled = gc.isenabled()
    gc.disable()
    try:
        for _ in range(repeats):
            for name in STAGES:
                samples[name].append(_per_call_us(calls[name], loops))
    finally:
        if gc_was_enabled:
            gc.enable()
    result: dict[str, Any] = {"repeats": repeats, "loops": loops}
    result.update({f"{name}_us": statistics.median(samples[name]) for name in STAGES})
    result["sum_us"] = sum(result[f"{name}_us"] for name in SUMMED)
    return result


def format_table(result: dict[str, Any]) -> str:
    labels = {
        "supervisor": "supervisor update (RUNNING, inputs fresh)",
        "encoder_readings": "encoder port: four wheel readings",
        "trajectory": "trajectory sample (ramped circle)",
        "recorder": "run recorder: one row",
        "truth_log": "truth log: one row",
        "plant_truth": "physical plant truth()",
        "loop_tick": "loop tick (IO and law replayed)",
    }
    lines = ["per-tick glue outside frames, law and plant, CPU-time median per call (interleaved)"]
    lines += [f"  {labels[name]:<44} {result[f'{name}_us']:7.2f} µs" for name in SUMMED]
    lines.append(f"  {'sum':<44} {result['sum_us']:7.2f} µs")
    lines.append(f"  {labels['loop_tick']:<44} {result['loop_tick_us']:7.2f} µs")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=200, help="samples per stage")
    parser.add_argument("--loops", type=int, default=50, help="calls per sample")
    args = parser.parse_args(argv)
    if args.repeats < 1 or args.loops < 1:
        parser.error(f"--repeats and --loops: must be >= 1, got {args.repeats}, {args.loops}")
    print(format_table(run(args.repeats, args.loops)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
