"""Controller benchmark: one tracking-controller step, general law against generated law.

For each constraint set (default 1234 and 14) and two configurations — ``paper`` (the paper's
law alone: no slip compensation, clip feedback, traction limiter, governor or ground estimation)
and ``default`` (the shipped config, every robust addition on) — both controllers are built from
the same settings (``controller.law: general`` → :class:`~firmware_py.control.tracking.
TrackingController`, ``generated`` → :class:`~firmware_py.control.generated.
GeneratedTrackingController`) and stepped from the same state: the platform at 0.9 m/s in a
gentle turn, a few cm off the reference, wheels slipping a little (the law unclipped, as on a
tracked circle).  A sample is ``loops`` steps of one controller (CPU time, ``time.process_time``,
garbage collector off); samples of the two alternate, so machine load hits both alike; the
median per step over ``repeats`` samples is reported with the ratio.  Targets: ≤ 10 µs (S = 1234)
and ≤ 12 µs (S = 14) per step of the generated paper law.

Run: ``python -m ssmp_tools.benchmarks.bench_controller`` (or ``ssmp bench controller``).
"""

from __future__ import annotations

import argparse
import gc
import statistics
import sys
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from firmware_py.config import controller_settings, load_config, platform_parameters, settings_of
from firmware_py.control.factory import build_controller
from firmware_py.control.samson import Pose
from firmware_py.control.tracking import ControllerState, Measurement
from firmware_py.trajectory.base import TrajectorySample

TARGET_US = {"1234": 10.0, "14": 12.0}
PAPER_LAW = {
    "slip_compensation": False,
    "clip_feedback": False,
    "sideslip_rate": False,
    "traction": {"enabled": False},
    "governor": {"enabled": False},
    "ground_estimation": {"enabled": False},
}
CONFIGURATIONS = ("paper", "default")
LAWS = ("general", "generated")


def _controller(label: str, configuration: str, law: str) -> Any:
    overrides: dict[str, Any] = {"constraint_set": label, "law": law}
    if configuration == "paper":
        overrides.update(PAPER_LAW)
    cfg = load_config(overrides={"controller": overrides})
    return build_controller(
        settings_of(cfg).controller, platform_parameters(cfg), controller_settings(cfg)
    )


def _tick() -> tuple[Measurement, TrajectorySample]:
    """The benchmark's state: 0.9 m/s, 0.1 rad/s, 5 cm off the reference, a little slip."""
    nu = np.array([0.9, 0.01, 0.1, 3.6, 3.4, 3.3, 3.5])  # vx, vy, ω, θ̇1..θ̇4 (body frame)
    desired = TrajectorySample(1.0, 0.2, 0.0, 0.05, 1.0, 0.1, 0.0, 0.0)
    return Measurement(Pose(0.1, -0.05, 0.02), nu), desired


def _sample(controller: Any, state: ControllerState, tick: tuple, loops: int) -> float:
    measurement, desired = tick
    step = controller.step
    start = time.process_time()
    for _ in range(loops):
        step(state, measurement, desired)
    return (time.process_time() - start) / loops


def run(
    sets: Sequence[str] = ("1234", "14"), repeats: int = 200, loops: int = 100
) -> dict[str, Any]:
    """Median µs per step of each law, per constraint set and configuration (see module doc)."""
    tick = _tick()
    rows = []
    for label in sets:
        for configuration in CONFIGURATIONS:
            controllers = [_controller(label, configuration, law) for law in LAWS]
            states = [c.step(ControllerState(), *tick)[0] for c in controllers]
            samples: list[list[float]] = [[] for _ in LAWS]
            gc_was_enabled = gc.isenabled()
            gc.disable()
            try:
                for _ in range(repeats):
                    for k, controller in enumerate(controllers):
                        samples[k].append(_sample(controller, states[k], tick, loops))
            finally:
                if gc_was_enabled:
                    gc.enable()
            general, generated = (statistics.median(s) * 1e6 for s in samples)
            rows.append(
                {
                    "constraint_set": label,
                    "configuration": configuration,
                    "general_us": general,
                    "generated_us": generated,
                    "ratio": general / generated,
                    "target_us": TARGET_US.get(label) if configuration == "paper" else None,
                }
            )
    return {"repeats": repeats, "loops": loops, "rows": rows}


def format_table(result: dict[str, Any]) -> str:
    lines = [
        "controller step, CPU-time median per step (general and generated interleaved)",
        "| set | configuration | general µs | generated µs | ratio | target |",
        "|---|---|---:|---:|---:|---|",
    ]
    for row in result["rows"]:
        target = row["target_us"]
        verdict = "—"
        if target is not None:
            verdict = f"≤ {target:g}: {'met' if row['generated_us'] <= target else 'missed'}"
        lines.append(
            f"| {row['constraint_set']} | {row['configuration']} | {row['general_us']:.2f} | "
            f"{row['generated_us']:.2f} | {row['ratio']:.1f}× | {verdict} |"
        )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sets", nargs="+", default=["1234", "14"], help="constraint sets")
    parser.add_argument("--repeats", type=int, default=200, help="samples per law")
    parser.add_argument("--loops", type=int, default=100, help="steps per sample")
    args = parser.parse_args(argv)
    print(format_table(run(args.sets, args.repeats, args.loops)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
