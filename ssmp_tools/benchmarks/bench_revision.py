"""Old against new in one process: the plant period and the glue stages of an earlier revision.

The modules of revision ``REV`` (``git show REV:path``, so run it inside the repository) are
loaded under their own names beside this tree's (``git`` runs in the checkout this module
belongs to): the physical plant (``physical.py`` with its
``physical_scalar.py``), the ideal plant (``ideal.py`` with ``ideal_scalar.py``), the
supervisor, the encoder port, the circle and ramp samplers, the truth log. Each stage is timed
on both, interleaved sample by sample: CPU time (``time.process_time``), garbage collector off,
median per call. The plant period is one 2 ms
``step`` + ``truth()`` of the shipped physical plant (the ``bench_plant --stage plant`` loop),
the ideal period the same for the default config's ideal plant;
the glue stages are those of :mod:`ssmp_tools.benchmarks.bench_glue`, on the state of a short
lockstep run. A stage whose modules the revision lacks is skipped with the reason.

Run: ``python -m ssmp_tools.benchmarks.bench_revision REV`` (e.g. the commit before a change).
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import statistics
import subprocess
import sys
import time
import types
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

REPOSITORY = Path(__file__).resolve().parents[2]  # the checkout this module is part of


class RevisionUnavailable(RuntimeError):
    """``git show`` could not give a file of the revision."""


def load_module(revision: str, path: str, alias: str, rename: dict[str, str]) -> Any:
    """Module ``path`` of ``revision`` as a new module ``alias``; ``rename`` maps an import
    line's module to another alias (``{"sim_bus.plant.physical_scalar": "old_scalar"}``)."""
    try:
        source = subprocess.run(
            ["git", "show", f"{revision}:{path}"],
            check=True,
            capture_output=True,
            text=True,
            cwd=REPOSITORY,
        ).stdout
    except (OSError, subprocess.CalledProcessError) as exc:
        raise RevisionUnavailable(f"{revision}:{path}: {exc}") from None
    for module, other in rename.items():
        source = source.replace(f"from {module} import", f"from {other} import")
    module = types.ModuleType(alias)
    module.__file__ = f"{revision}:{path}"
    sys.modules[alias] = module
    exec(compile(source, module.__file__, "exec"), module.__dict__)  # the project's own code
    return module


SUPERVISOR_PATHS = ("firmware_py/safety/supervisor.py", "firmware_py/runtime/supervisor.py")
"""Where the supervisor lives, newest first (it moved out of ``runtime/`` into ``safety/``)."""


def _first_module(revision: str, paths: tuple[str, ...], alias: str) -> Any:
    """The first of ``paths`` that exists at ``revision``, loaded as ``alias``."""
    for path in paths[:-1]:
        try:
            return load_module(revision, path, alias, {})
        except RevisionUnavailable:
            continue
    return load_module(revision, paths[-1], alias, {})


def _per_call_us(call: Callable[[], Any], loops: int) -> float:
    start = time.process_time()
    for _ in range(loops):
        call()
    return (time.process_time() - start) / loops * 1e6


def _plant_period(
    old_plant_class: Any, kind: str = "physical"
) -> tuple[Callable[[], Any], Callable[[], Any]]:
    """(old, new) calls of one period of the shipped ``kind`` plant: step(τ, 2 ms) then
    truth()."""
    from sim_bus.plant.ideal import IdealPlant
    from sim_bus.plant.physical import PhysicalPlant
    from ssmp_tools.settings import load_config
    from ssmp_tools.simulation import build_plant

    template = build_plant(load_config(None, {"sim": {"plant": kind}}))

    def period_of(cls: Any) -> Callable[[], Any]:
        if kind == "physical":
            plant = cls(template.params, template.physical, max_step_s=template.max_step_s)
        else:
            plant = cls(template.params, template.constraint_set, max_step_s=template.max_step_s)
        plant.reset(0.0, 0.0, 0.0, vx=1.0, omega=0.1)
        step, truth = plant.step, plant.truth
        counter = [0]

        def period() -> Any:
            counter[0] += 1
            step(3.0 + 1e-3 * (counter[0] % 1000), 4.0, 0.002)
            return truth()

        return period

    return period_of(old_plant_class), period_of(
        PhysicalPlant if kind == "physical" else IdealPlant
    )


def stage_pairs(revision: str) -> tuple[dict[str, tuple[Callable[[], Any], ...]], list[str]]:
    """Per stage (old call, new call), and the stages skipped with why."""
    from ssmp_tools.benchmarks import bench_glue

    pairs: dict[str, tuple[Callable[[], Any], ...]] = {}
    skipped: list[str] = []
    state = bench_glue.lockstep_state()
    new = bench_glue.stage_calls(state)
    try:
        load_module(revision, "sim_bus/plant/physical_scalar.py", "old_physical_scalar", {})
        physical = load_module(
            revision,
            "sim_bus/plant/physical.py",
            "old_physical",
            {"sim_bus.plant.physical_scalar": "old_physical_scalar"},
        )
        pairs["plant_period"] = _plant_period(physical.PhysicalPlant)
    except (RevisionUnavailable, AttributeError, ImportError) as exc:
        skipped.append(f"plant_period: {exc}")
    try:
        load_module(revision, "sim_bus/plant/ideal_scalar.py", "old_ideal_scalar", {})
        ideal = load_module(
            revision,
            "sim_bus/plant/ideal.py",
            "old_ideal",
            {"sim_bus.plant.ideal_scalar": "old_ideal_scalar"},
        )
        pairs["ideal_period"] = _plant_period(ideal.IdealPlant, "ideal")
    except (RevisionUnavailable, AttributeError, ImportError) as exc:
        skipped.append(f"ideal_period: {exc}")
    health, supervisor = state["health"], state["supervisor"]
    try:
        old = _first_module(revision, SUPERVISOR_PATHS, "old_supervisor")
        old_supervisor = old.Supervisor(supervisor.limits)
        for name in ("detail", "_init_since", "_start_requested", "_foreign_seen"):
            setattr(old_supervisor, name, getattr(supervisor, name))
        old_supervisor.state = old.State(int(supervisor.state))
        old_supervisor.reason = old.FaultReason(int(supervisor.reason))
        pairs["supervisor"] = (lambda: old_supervisor.update(health), new["supervisor"])
    except (RevisionUnavailable, AttributeError, ImportError) as exc:
        skipped.append(f"supervisor: {exc}")
    encoders = state["encoders"]
    try:
        old = load_module(revision, "firmware_py/estimation/encoder_port.py", "old_port", {})
        config = encoders.config
        old_port = old.EncoderPort(
            old.EncoderPortConfig(config.estimator, wheel_signs=config.wheel_signs)
        )
        old_port._estimators = encoders._estimators  # the same estimators, fed by the run
        now = state["now"]
        pairs["encoder_readings"] = (lambda: old_port.readings(now), new["encoder_readings"])
    except (RevisionUnavailable, AttributeError, ImportError) as exc:
        skipped.append(f"encoder_readings: {exc}")
    trajectory = state["trajectory"]
    try:
        base = "firmware_py.trajectory.base"
        load_module(revision, "firmware_py/trajectory/base.py", "old_base", {})
        circle = load_module(
            revision, "firmware_py/trajectory/circle.py", "old_circle", {base: "old_base"}
        )
        ramp = load_module(
            revision, "firmware_py/trajectory/ramp.py", "old_ramp", {base: "old_base"}
        )
        inner = trajectory.base
        fields = {f.name: getattr(inner, f.name) for f in dataclasses.fields(inner) if f.init}
        old_trajectory = ramp.RampedStart(circle.Circle(**fields), trajectory.ramp_s)
        sample_time = state["sample_time"]
        pairs["trajectory"] = (lambda: old_trajectory.sample(sample_time), new["trajectory"])
    except (RevisionUnavailable, AttributeError, ImportError, TypeError) as exc:
        skipped.append(f"trajectory: {exc}")
    try:
        old = load_module(revision, "sim_bus/truth_log.py", "old_truth_log", {})
        old_log = old.TruthLog(state["wheel_radius"])
        old_log.limit(4096)
        truth, now = state["truth"], state["now"]
        pairs["truth_log"] = (
            lambda: old_log.record(now, 7, truth, (3.0, 4.0), (1, 1), (0, 0)),
            new["truth_log"],
        )
    except (RevisionUnavailable, AttributeError, ImportError) as exc:
        skipped.append(f"truth_log: {exc}")
    return pairs, skipped


def run(revision: str, repeats: int = 100, loops: int = 50) -> dict[str, Any]:
    """Median CPU µs per call, old (``revision``) and new, per stage (module doc)."""
    pairs, skipped = stage_pairs(revision)
    samples: dict[str, tuple[list[float], list[float]]] = {name: ([], []) for name in pairs}
    gc_was_enabled = gc.isenabled()
    gc.disable()
    try:
        for _ in range(repeats):
            for name, (old, new) in pairs.items():
                samples[name][0].append(_per_call_us(old, loops))
                samples[name][1].append(_per_call_us(new, loops))
    finally:
        if gc_was_enabled:
            gc.enable()
    stages = {
        name: {"old_us": statistics.median(old), "new_us": statistics.median(new)}
        for name, (old, new) in samples.items()
    }
    return {"revision": revision, "repeats": repeats, "stages": stages, "skipped": skipped}


def format_table(result: dict[str, Any]) -> str:
    lines = [
        f"old ({result['revision']}) against this tree, CPU-time median per call (interleaved)",
        f"  {'stage':<18} {'old':>8} {'new':>8} {'ratio':>6}",
    ]
    for name, figures in result["stages"].items():
        old, new = figures["old_us"], figures["new_us"]
        lines.append(f"  {name:<18} {old:8.2f} {new:8.2f} {old / new:6.2f}")
    lines += [f"  skipped {why}" for why in result["skipped"]]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("revision", help="git revision to compare with, e.g. HEAD~3")
    parser.add_argument("--repeats", type=int, default=100, help="samples per stage")
    parser.add_argument("--loops", type=int, default=50, help="calls per sample")
    args = parser.parse_args(argv)
    if args.repeats < 1 or args.loops < 1:
        parser.error(f"--repeats and --loops: must be >= 1, got {args.repeats}, {args.loops}")
    print(format_table(run(args.revision, args.repeats, args.loops)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
