"""How the parts are put together: the vehicle loads no simulator, the loop is built and run
directly (overrun rule included), and the direct link runs under the same loop and supervisor."""

from __future__ import annotations

import itertools
import json
import subprocess
import sys

import pytest

from firmware_py.config import controller_settings, platform_parameters, settings_of
from firmware_py.control.factory import build_controller
from firmware_py.control.governor import PathState
from firmware_py.runtime.firmware import build_firmware, loop_settings, supervisor_limits
from firmware_py.runtime.loop import HEARTBEAT_PAYLOAD, SYNC_PAYLOAD, FirmwareLoop, TickResult
from firmware_py.safety.supervisor import State, Supervisor
from firmware_py.trajectory import Circle
from hal.clock import SimClock
from hal.packed import PackedCodec
from sim_bus.parameters import PlantParameters
from sim_bus.plant.ideal import IdealPlant
from ssmp_tools.direct_link import DirectIO
from ssmp_tools.settings import load_config
from ssmp_tools.simulation import run_simulation


def test_the_daemon_loads_no_simulator_and_no_tooling_module() -> None:
    code = (
        "import json, sys; import firmware_py.runtime.daemon; "
        "print(json.dumps(sorted(m for m in sys.modules "
        "if m.split('.')[0] in ('sim_bus', 'ssmp_tools'))))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout
    assert json.loads(out) == []
    # the probe itself can see a loaded module: the tooling does load the simulator
    probe = code.replace("firmware_py.runtime.daemon", "ssmp_tools.simulation")
    seen = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True).stdout
    assert "sim_bus.node" in json.loads(seen)


def named_payload(name: str, signals) -> dict:
    """A frame's payload as the loop handed it to ``send_frame`` (by name, or a tuple in the
    DBC's payload order), by signal name."""
    if isinstance(signals, tuple):
        names = PackedCodec.default().frame(name).payload_signals
        return dict(zip(names, signals, strict=True))
    return dict(signals)


def test_the_loop_orders_its_sync_and_heartbeat_tuples_as_the_dbc_does() -> None:
    codec = PackedCodec.default()
    assert codec.frame("Sync").payload_signals == SYNC_PAYLOAD
    assert codec.frame("ControllerHeartbeat").payload_signals == HEARTBEAT_PAYLOAD


class SlowOnce(DirectIO):
    """The direct link, with one tick whose command takes ``stall_s`` of loop-clock time."""

    def __init__(self, plant: IdealPlant, clock: SimClock, stall_at: int, stall_s: float):
        super().__init__(plant)
        self.clock, self.stall_at, self.stall_s = clock, stall_at, stall_s
        self.commands = 0

    def command(self, torques, now, enable):
        super().command(torques, now, enable)
        self.commands += 1
        if self.commands == self.stall_at:
            self.clock.advance(self.stall_s)


def _direct_loop(io_factory) -> tuple[FirmwareLoop, list[TickResult]]:
    cfg = load_config()
    clock = SimClock()
    plant = IdealPlant(PlantParameters.paper(), "1234")
    trajectory = Circle()
    start = trajectory.sample(0.0)
    plant.reset(start.x, start.y, start.phi)
    ticks: list[TickResult] = []
    loop = FirmwareLoop(
        loop_settings(cfg),
        io_factory(plant, clock),
        clock,
        build_controller(
            settings_of(cfg).controller, platform_parameters(cfg), controller_settings(cfg)
        ),
        trajectory,
        Supervisor(supervisor_limits(cfg)),
        observer=ticks.append,
    )
    return loop, ticks


def test_a_loop_built_directly_tracks_on_the_direct_link() -> None:
    loop, ticks = _direct_loop(lambda plant, clock: DirectIO(plant))
    loop.run(duration_s=1.0)
    assert loop.supervisor.state is State.RUNNING
    assert loop.stats.misses == 0
    period = loop.settings.period
    times = [t.time for t in ticks]
    assert times[1] - times[0] == pytest.approx(period)
    running = [t for t in ticks if t.state is State.RUNNING]
    assert len(running) == pytest.approx(1.0 / period, abs=1)
    assert all(t.output is not None for t in running)


def test_an_overrun_counts_a_miss_and_the_schedule_skips_to_the_next_future_deadline() -> None:
    stall = 2.5  # periods of compute time in one tick
    loop, ticks = _direct_loop(
        lambda plant, clock: SlowOnce(plant, clock, stall_at=20, stall_s=stall * 0.002)
    )
    loop.run(duration_s=0.2)
    period = loop.settings.period
    assert period == 0.002
    gaps = [round((b.time - a.time) / period, 6) for a, b in itertools.pairwise(ticks)]
    assert loop.stats.misses == 1
    assert gaps.count(1.0) == len(gaps) - 1  # every other tick on its deadline
    assert 3.0 in gaps  # the late tick's next deadline: t0 + 3T, never a burst of catch-ups
    assert loop.stats.max_lateness == 0.0  # the skipped-to deadline is in the future


@pytest.mark.slow
def test_the_direct_link_runs_under_the_supervisor_and_tracks_the_circle() -> None:
    outcome = run_simulation(load_config(), link="direct")
    report = outcome.report
    assert report["link"] == "direct"
    assert report["supervisor"]["state"] == "RUNNING"  # ran the whole duration
    assert [t["to"] for t in report["supervisor"]["transitions"]][:2] == ["READY", "RUNNING"]
    assert report["final_position_error_m"] < 0.1
    assert outcome.loop is not None and outcome.loop.stats.count > 0


def test_one_composition_root_builds_the_same_firmware_over_any_io() -> None:
    cfg = load_config()
    plant = IdealPlant(PlantParameters.paper(), "1234")
    loop = build_firmware(cfg, SimClock(), io=DirectIO(plant))
    assert loop.settings.rate_hz == cfg["controller"]["rate_hz"]
    assert loop.controller.settings.constraint_set.label == cfg["controller"]["constraint_set"]
    with pytest.raises(ValueError, match="needs a bus, a port or an io"):
        build_firmware(cfg, SimClock())


def test_a_protocol_the_simulator_does_not_emulate_is_one_config_error() -> None:
    from firmware_py.config import ConfigError
    from ssmp_tools.simulation import simulator_node

    cfg = load_config(None)
    cfg["drivers"]["protocol"] = "ethercat"  # a firmware plugin the simulator has no drive for
    plant = IdealPlant(PlantParameters.paper(), "1234")
    with pytest.raises(
        ConfigError, match=r"drivers.protocol: 'ethercat'.*emulates: native, cia402"
    ):
        simulator_node(cfg, plant, None, SimClock())  # type: ignore[arg-type]


class RealTimeOnly:
    """A stateful reference that must be sampled at monotonic run time (as CommandReference and
    PausablePath must): it records every time it is asked for and refuses a step back."""

    retimable = False

    def __init__(self, base: Circle) -> None:
        self.base, self.name, self.duration_s = base, "realtime-only", None
        self.asked: list[float] = []

    def admissible(self) -> bool:
        return True

    def sample(self, t: float):
        assert not self.asked or t >= self.asked[-1], (t, self.asked[-1])
        self.asked.append(t)
        return self.base.sample(t)


def test_the_governor_never_re_times_a_reference_that_runs_in_real_time() -> None:
    """The governor samples a path at its own lagging path time s; a reference integrated in
    real time would then run backwards (the HIL daemon died of exactly that): such a reference
    is sampled at run time, tick by tick."""
    loop, ticks = _direct_loop(lambda plant, clock: DirectIO(plant))
    assert loop.controller.governor is not None  # the recommended configuration governs
    reference = RealTimeOnly(Circle())
    loop.trajectory = reference
    loop._path = PathState(s=0.0, s_dot=0.5, s_ddot=0.0)  # a governor that has slowed the path
    loop.run(duration_s=0.5)
    running = [t for t in ticks if t.state is State.RUNNING]
    assert len(reference.asked) == len(running) > 200
    start = running[0].time
    assert reference.asked == pytest.approx([t.time - start for t in running])


class RecordingIO(DirectIO):
    """The direct link, keeping the frames the loop sends and how it asks to collect."""

    def __init__(self, plant: IdealPlant) -> None:
        super().__init__(plant)
        self.sent: list[tuple[str, dict]] = []
        self.collects: list[tuple[float, object]] = []

    def send_frame(self, name, signals):
        self.sent.append((name, named_payload(name, signals)))

    def receive(self, now, timeout=0.0, poll_clock=None):
        self.collects.append((timeout, poll_clock))
        return 0


def test_settings_replaced_between_ticks_apply_from_the_next_tick() -> None:
    from dataclasses import replace

    loop, _ = _direct_loop(lambda plant, clock: RecordingIO(plant))
    io = loop.io
    assert isinstance(io, RecordingIO)
    first = loop.settings
    loop.tick(0.0)
    poll = not first.collect_poll
    loop.settings = replace(first, rate_hz=250.0, collect_timeout_s=0.0, collect_poll=poll)
    loop.tick(0.004)
    syncs = [signals["CyclePeriod"] for name, signals in io.sent if name == "Sync"]
    assert syncs == [round(1e6 / first.rate_hz), 4000]
    assert io.collects[0] == (first.collect_timeout_s, loop.clock if first.collect_poll else None)
    assert io.collects[1] == (0.0, loop.clock if poll else None)
