"""Controller benchmark: one tracking-controller step, general law against generated law.

For each constraint set (default 1234 and 14) and three configurations — ``paper`` (the paper's
law alone: no slip compensation, clip feedback, traction limiter, governor or ground estimation),
``shipped`` (the shipped config, ``ssmp_config/default.yaml``: every robust addition on) and
``shipped, bound reached`` (the same with the traction bounds below the torques asked, so the
step takes the traction bound's second solve) —
both controllers are built from the same settings (``controller.law: general`` →
:class:`~firmware_py.control.tracking.TrackingController`, ``generated`` →
:class:`~firmware_py.control.generated.GeneratedTrackingController`) and stepped from the same
state: the platform at 0.9 m/s in a gentle turn, a few cm off the reference, wheels slipping a
little (the law unclipped and, but in the third row, no traction bound reached).  A sample is
``loops`` steps of one controller (CPU time, ``time.process_time``, garbage collector off);
samples of the controllers alternate, so machine load hits them alike; the median per step over
``repeats`` samples is reported with the ratio.  Targets: ≤ 10 µs (S = 1234) and ≤ 12 µs
(S = 14) per step of the generated paper law, ≤ 15 µs for the shipped config.

``--against DIR`` adds a third controller to each row: the generated law of another source tree
(a checkout of an older commit, e.g. ``git worktree add /tmp/old COMMIT``), imported in the same
process and interleaved with the other two, so old and new are measured under the same load.

Run: ``python -m ssmp_tools.benchmarks.bench_controller`` (or ``ssmp bench controller``).
"""

from __future__ import annotations

import argparse
import gc
import importlib
import statistics
import sys
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from firmware_py.config import controller_settings, load_config, platform_parameters, settings_of
from firmware_py.control.factory import build_controller
from firmware_py.control.samson import Pose
from firmware_py.control.tracking import ControllerState, Measurement
from firmware_py.trajectory.base import TrajectorySample

# µs per step of the generated law, per (constraint set, configuration)
TARGET_US = {
    ("1234", "paper"): 10.0,
    ("14", "paper"): 12.0,
    ("1234", "shipped"): 15.0,
    ("14", "shipped"): 15.0,
}
PAPER_LAW = {
    "slip_compensation": False,
    "clip_feedback": False,
    "sideslip_rate": False,
    "traction": {"enabled": False},
    "governor": {"enabled": False},
    "ground_estimation": {"enabled": False},
}
CONFIGURATIONS = ("paper", "shipped", "shipped, bound reached")
# The traction limiter's integral bounds (N·m) of the "bound reached" row: below the torques the
# law asks at the benchmark's state, so the step takes the traction bound's second solve (most
# ticks of a lockstep run on the physical plant do).
REACHED_CAPS = (1.0, 1.0)
# top-level packages a controller is built from: swapped out while another tree is imported
TREE_PACKAGES = ("firmware_py", "ssmp_config")
LAWS = ("general", "generated")


def _first_state(controller: Any, tick: tuple, configuration: str, state_type: Any) -> Any:
    """The state after one step from ``state_type()``; for the "bound reached" row with the
    traction bounds at :data:`REACHED_CAPS` (a vector for the general law, a tuple for the
    generated one, as each keeps them)."""
    state = controller.step(state_type(), *tick)[0]
    if configuration != "shipped, bound reached":
        return state
    caps = state.traction_caps
    low = np.array(REACHED_CAPS) if isinstance(caps, np.ndarray) else REACHED_CAPS
    return replace(state, traction_caps=low)


def _overrides(label: str, configuration: str, law: str) -> dict[str, Any]:
    overrides: dict[str, Any] = {"constraint_set": label, "law": law}
    if configuration == "paper":
        overrides.update(PAPER_LAW)
    return {"controller": overrides}


def _controller(label: str, configuration: str, law: str) -> Any:
    cfg = load_config(overrides=_overrides(label, configuration, law))
    return build_controller(
        settings_of(cfg).controller, platform_parameters(cfg), controller_settings(cfg)
    )


def _tick() -> tuple[Measurement, TrajectorySample]:
    """The benchmark's state: 0.9 m/s, 0.1 rad/s, 5 cm off the reference, a little slip."""
    nu = np.array([0.9, 0.01, 0.1, 3.6, 3.4, 3.3, 3.5])  # vx, vy, ω, θ̇1..θ̇4 (body frame)
    desired = TrajectorySample(1.0, 0.2, 0.0, 0.05, 1.0, 0.1, 0.0, 0.0)
    return Measurement(Pose(0.1, -0.05, 0.02), nu), desired


def _tree_controllers(tree: Path, specs: Sequence[tuple[str, str]]) -> list[tuple[Any, Any]]:
    """(generated controller, its first state) of the source tree ``tree`` for each
    (constraint set, configuration), built in this process: the packages of
    :data:`TREE_PACKAGES` are imported from ``tree`` and this tree's modules restored after (the
    built objects keep the other tree's code).  The tick is this tree's (duck-typed fields)."""
    if not (tree / "firmware_py" / "control").is_dir():
        raise SystemExit(f"--against {tree}: no firmware_py/control there (a source checkout?)")
    own = {n: m for n, m in sys.modules.items() if n.split(".")[0] in TREE_PACKAGES}
    for name in own:
        del sys.modules[name]
    sys.path.insert(0, str(tree))
    try:
        config = importlib.import_module("firmware_py.config")
        factory = importlib.import_module("firmware_py.control.factory")
        tracking = importlib.import_module("firmware_py.control.tracking")
        built = []
        for label, configuration in specs:
            cfg = config.load_config(overrides=_overrides(label, configuration, "generated"))
            controller = factory.build_controller(
                config.settings_of(cfg).controller,
                config.platform_parameters(cfg),
                config.controller_settings(cfg),
            )
            state = _first_state(controller, _tick(), configuration, tracking.ControllerState)
            built.append((controller, state))
        return built
    finally:
        sys.path.remove(str(tree))
        for name in [n for n in sys.modules if n.split(".")[0] in TREE_PACKAGES]:
            del sys.modules[name]
        sys.modules.update(own)


def _sample(controller: Any, state: Any, tick: tuple, loops: int) -> float:
    measurement, desired = tick
    step = controller.step
    start = time.process_time()
    for _ in range(loops):
        step(state, measurement, desired)
    return (time.process_time() - start) / loops


def run(
    sets: Sequence[str] = ("1234", "14"),
    repeats: int = 200,
    loops: int = 100,
    against: Path | None = None,
) -> dict[str, Any]:
    """Median µs per step of each law, per constraint set and configuration (see module doc)."""
    tick = _tick()
    specs = [(label, configuration) for label in sets for configuration in CONFIGURATIONS]
    others = _tree_controllers(against, specs) if against is not None else None
    rows = []
    for index, (label, configuration) in enumerate(specs):
        controllers = [_controller(label, configuration, law) for law in LAWS]
        states = [_first_state(c, tick, configuration, ControllerState) for c in controllers]
        if others is not None:
            controllers.append(others[index][0])
            states.append(others[index][1])
        samples: list[list[float]] = [[] for _ in controllers]
        gc_was_enabled = gc.isenabled()
        gc.disable()
        try:
            for _ in range(repeats):
                for k, controller in enumerate(controllers):
                    samples[k].append(_sample(controller, states[k], tick, loops))
        finally:
            if gc_was_enabled:
                gc.enable()
        medians = [statistics.median(s) * 1e6 for s in samples]
        general, generated = medians[0], medians[1]
        row = {
            "constraint_set": label,
            "configuration": configuration,
            "general_us": general,
            "generated_us": generated,
            "ratio": general / generated,
            "target_us": TARGET_US.get((label, configuration)),
        }
        if others is not None:
            row["against_us"] = medians[2]
        rows.append(row)
    result: dict[str, Any] = {"repeats": repeats, "loops": loops, "rows": rows}
    if against is not None:
        result["against"] = str(against)
    return result


def format_table(result: dict[str, Any]) -> str:
    against = "against" in result
    lines = [
        "controller step, CPU-time median per step (every column interleaved in one process)",
        "| set | configuration | general µs | generated µs | ratio |"
        + (" generated, --against µs |" if against else "")
        + " target |",
        "|---|---|---:|---:|---:|" + ("---:|" if against else "") + "---|",
    ]
    for row in result["rows"]:
        target = row["target_us"]
        verdict = "—"
        if target is not None:
            verdict = f"≤ {target:g}: {'met' if row['generated_us'] <= target else 'missed'}"
        other = f" {row['against_us']:.2f} |" if against else ""
        lines.append(
            f"| {row['constraint_set']} | {row['configuration']} | {row['general_us']:.2f} | "
            f"{row['generated_us']:.2f} | {row['ratio']:.1f}× |{other} {verdict} |"
        )
    if against:
        lines.append(f"--against: {result['against']}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sets", nargs="+", default=["1234", "14"], help="constraint sets")
    parser.add_argument("--repeats", type=int, default=200, help="samples per law")
    parser.add_argument("--loops", type=int, default=100, help="steps per sample")
    parser.add_argument(
        "--against",
        type=Path,
        default=None,
        help="a source tree of another commit: its generated law interleaved as a third column",
    )
    args = parser.parse_args(argv)
    print(format_table(run(args.sets, args.repeats, args.loops, args.against)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
