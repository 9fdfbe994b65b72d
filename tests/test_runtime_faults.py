"""Every supervisor path, end to end over the CAN bus in lockstep: the simulator injects the
fault, the firmware's supervisor names it, and the drives see zero torque within one period."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from firmware_py.config import load_config
from firmware_py.safety.supervisor import FaultReason, State
from firmware_py.trajectory import Circle
from hal.lockstep_bus import FrameEndpoint
from hal.packed import PackedCodec
from ssmp_tools.simulation import run_simulation

FAULT_AT = 1.0  # s of simulated time (the run starts RUNNING a few ticks after t = 0)
PERIOD = 0.002


def _run(faults=(), duration=2.0, **kwargs):
    cfg = load_config(None, {"sim": {"duration_s": duration, "faults": list(faults)}})
    torques: list[tuple[float, float, float]] = []

    def hook(node):
        handle = node.handle

        def recording_handle(msg):
            handle(msg)
            torques.append((node.time, *node.applied_torques))

        node.handle = recording_handle
        if "node_hook" in kwargs:
            kwargs["node_hook"](node)

    outcome = run_simulation(cfg, node_hook=hook, trajectory=kwargs.get("trajectory"))
    return outcome, torques


def _fault_transition(outcome):
    return next(
        t
        for t in outcome.loop.supervisor.transitions
        if t.target is not State.READY and t.target is not State.RUNNING
    )


def _assert_zero_torque_within_one_period(torques, t_fault):
    after = [(t, a, b) for t, a, b in torques if t >= t_fault + PERIOD + 1e-9]
    assert after, "the run ended before the drives could react"
    assert all(a == 0.0 and b == 0.0 for _, a, b in after), after[:3]
    before = [(a, b) for t, a, b in torques if FAULT_AT - 0.5 < t < t_fault]
    assert any(a != 0.0 or b != 0.0 for a, b in before)  # it was really driving before


@pytest.mark.parametrize(
    ("fault", "reason", "detail"),
    [
        (
            {"kind": "silence", "node": "encoder2", "start_s": FAULT_AT},
            FaultReason.ENCODER_SILENT,
            "encoder 2",
        ),
        (
            {"kind": "silence", "node": "localization", "start_s": FAULT_AT},
            FaultReason.LOCALIZATION_SILENT,
            "localization",
        ),
        (
            {"kind": "silence", "node": "driverL", "start_s": FAULT_AT},
            FaultReason.DRIVER_SILENT,
            "left driver",
        ),
        (
            {
                "kind": "driver_fault",
                "node": "driverR",
                "fault": "over_temperature",
                "start_s": FAULT_AT,
            },
            FaultReason.DRIVER_FAULT,
            "right driver",
        ),
        (
            {
                "kind": "corrupt",
                "frames": ["DriverStatusL", "DriverStatusR"],
                "probability": 0.5,
                "start_s": FAULT_AT,
            },
            FaultReason.E2E_REJECTIONS,
            "rejected frames",
        ),
    ],
    ids=[
        "encoder-silence",
        "localization-silence",
        "driver-silence",
        "driver-fault",
        "corrupted-frames",
    ],
)
def test_injected_fault_ends_in_fault_state_and_zero_torque(fault, reason, detail):
    outcome, torques = _run([fault])
    transition = _fault_transition(outcome)
    assert transition.target is State.FAULT
    assert transition.reason is reason
    assert detail in transition.detail
    assert FAULT_AT <= transition.time < FAULT_AT + 0.2
    _assert_zero_torque_within_one_period(torques, transition.time)
    assert outcome.report["faults"] and reason.name.lower() in outcome.report["faults"][0]


def test_a_few_corrupted_frames_are_rejected_and_tracking_continues():
    outcome, _ = _run(
        [{"kind": "corrupt", "frames": ["WheelEncoder3"], "probability": 0.01, "start_s": 0.5}],
        duration=3.0,
    )
    assert outcome.report["faults"] == []
    assert outcome.report["rejected_frames"].get("bad_crc", 0) >= 3


class _NanAfter:
    """A desired trajectory that turns into NaN: a non-finite value inside the loop."""

    def __init__(self, t_nan: float) -> None:
        self.base, self.t_nan = Circle(), t_nan
        self.name, self.duration_s = "circle-nan", None

    def admissible(self) -> bool:
        return True

    def sample(self, t: float):
        s = self.base.sample(t)
        return replace(s, v=math.nan) if t >= self.t_nan else s


def test_non_finite_value_ends_in_fault_and_zero_torque():
    outcome, torques = _run(trajectory=_NanAfter(FAULT_AT))
    transition = _fault_transition(outcome)
    assert transition.reason is FaultReason.NON_FINITE
    _assert_zero_torque_within_one_period(torques, transition.time)


def test_estop_frame_ends_in_estop_and_zero_torque():
    codec = PackedCodec.default()
    sent: list[float] = []
    buttons: list[FrameEndpoint] = []

    def estop_hook(node):
        handle = node.handle
        button = node._port.endpoint.channel.connect(receive_ids=())  # a third node
        buttons.append(button)

        def handle_with_button(frame):
            handle(frame)
            if node.time >= FAULT_AT and not sent:
                sent.append(node.time)
                button.send(codec.encode_signals("EStop", {"Active": 1, "Source": 1}))

        node.handle = handle_with_button

    outcome, torques = _run(node_hook=estop_hook)
    for button in buttons:
        button.shutdown()
    transition = _fault_transition(outcome)
    assert transition.target is State.ESTOP
    assert transition.reason is FaultReason.ESTOP
    _assert_zero_torque_within_one_period(torques, transition.time)


def test_stop_request_sends_zero_torque_within_one_period():
    cfg = load_config(None, {"sim": {"duration_s": 2.0}})
    torques: list[tuple[float, float, float]] = []
    holder: dict[str, object] = {}

    def hook(node):
        handle = node.handle

        def recording_handle(msg):
            handle(msg)
            torques.append((node.time, *node.applied_torques))

        node.handle = recording_handle

    from ssmp_tools import simulation

    original = simulation.FirmwareLoop.run

    def run_with_stop(self, *, duration_s=None, stop=None):
        holder["loop"] = self
        return original(self, duration_s=duration_s, stop=lambda: self.clock.now() >= FAULT_AT)

    simulation.FirmwareLoop.run = run_with_stop
    try:
        outcome = run_simulation(cfg, node_hook=hook)
    finally:
        simulation.FirmwareLoop.run = original
    transition = outcome.loop.supervisor.transitions[-1]
    assert transition.target is State.SAFE
    assert transition.reason is FaultReason.STOP_REQUESTED
    # The SAFE tick is the last one; its zero-torque commands reach the drives right after it.
    assert torques[-1][0] == pytest.approx(transition.time, abs=PERIOD)
    assert torques[-1][1:] == (0.0, 0.0)
    assert any(a != 0.0 for _, a, _ in torques[:-2])
