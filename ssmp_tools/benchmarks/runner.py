"""``ssmp bench [NAME]``: run the benchmarks, print their tables, optionally save them.

Each benchmark is a module with ``run(...) -> dict`` and ``format_table(dict) -> str``; the
parameters that describe the vehicle (encoder CPR, node timer, control rate) come from the config.
With ``--out DIR`` the results go to ``DIR/benchmarks.json`` (one key per benchmark, with the
machine it ran on) and plots, where a benchmark has one, next to it.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from firmware_py.config import settings_of

Runner = Callable[[Mapping[str, Any], float | None], dict[str, Any]]


def _estimator(cfg: Mapping[str, Any], duration_s: float | None) -> dict[str, Any]:
    from ssmp_tools.benchmarks import bench_estimator

    del duration_s  # a stage benchmark: fixed sample counts

    settings = settings_of(cfg)
    return bench_estimator.run(
        counts_per_rev=settings.estimator.counts_per_rev,
        timer_hz=settings.estimator.timer_hz,
        sample_hz=settings.controller.rate_hz,
    )


def _codec(cfg: Mapping[str, Any], duration_s: float | None) -> dict[str, Any]:
    from ssmp_tools.benchmarks import bench_codec

    del cfg, duration_s  # the codec benchmark depends only on the DBC
    return bench_codec.run()


def _controller(cfg: Mapping[str, Any], duration_s: float | None) -> dict[str, Any]:
    from ssmp_tools.benchmarks import bench_controller

    del cfg, duration_s  # a stage benchmark: the shipped config per constraint set
    return bench_controller.run()


def _safety(cfg: Mapping[str, Any], duration_s: float | None) -> dict[str, Any]:
    from ssmp_tools.benchmarks import bench_safety

    del cfg, duration_s  # a stage benchmark on the shipped config
    return bench_safety.run()


def _glue(cfg: Mapping[str, Any], duration_s: float | None) -> dict[str, Any]:
    from ssmp_tools.benchmarks import bench_glue

    del cfg, duration_s  # a stage benchmark on the shipped config
    return bench_glue.run()


def _plant(cfg: Mapping[str, Any], duration_s: float | None) -> dict[str, Any]:
    from ssmp_tools.benchmarks import bench_plant

    return bench_plant.run(settings_of(cfg).sim.duration_s if duration_s is None else duration_s)


def _loop(cfg: Mapping[str, Any], duration_s: float | None) -> dict[str, Any]:
    from ssmp_tools.benchmarks import bench_loop

    del cfg
    return bench_loop.run(LOOP_DEFAULT_S if duration_s is None else duration_s)


def _memory(cfg: Mapping[str, Any], duration_s: float | None) -> dict[str, Any]:
    from ssmp_tools.benchmarks import bench_memory

    del cfg
    return bench_memory.run(MEMORY_DEFAULT_S if duration_s is None else duration_s)


LOOP_DEFAULT_S = 5.0  # wall seconds per run of the real-time loop benchmark (16 runs)
MEMORY_DEFAULT_S = 1000.0  # simulated seconds of the memory benchmark (its target's run)


def _mission(cfg: Mapping[str, Any], duration_s: float | None) -> dict[str, Any]:
    from ssmp_tools.benchmarks import bench_mission

    rate = settings_of(cfg).controller.rate_hz
    if duration_s is None:
        return bench_mission.run(rate_hz=rate)
    return bench_mission.run(phase_s=duration_s / 4.0, rate_hz=rate)  # four phases


BENCHMARKS: dict[str, tuple[str, Runner]] = {
    "estimator": ("ssmp_tools.benchmarks.bench_estimator", _estimator),
    "codec": ("ssmp_tools.benchmarks.bench_codec", _codec),
    "controller": ("ssmp_tools.benchmarks.bench_controller", _controller),
    "safety": ("ssmp_tools.benchmarks.bench_safety", _safety),
    "glue": ("ssmp_tools.benchmarks.bench_glue", _glue),
    "plant": ("ssmp_tools.benchmarks.bench_plant", _plant),
    "loop": ("ssmp_tools.benchmarks.bench_loop", _loop),
    "memory": ("ssmp_tools.benchmarks.bench_memory", _memory),
    "mission": ("ssmp_tools.benchmarks.bench_mission", _mission),
}
# `ssmp bench all`: memory is minutes on its own
IN_ALL = ("estimator", "codec", "controller", "safety", "glue", "plant", "loop", "mission")


def machine() -> dict[str, Any]:
    """What the numbers were measured on."""
    return {
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
    }


def run_benchmarks(
    name: str,
    out_dir: Path | None,
    cfg: Mapping[str, Any],
    duration_s: float | None = None,
    *,
    plots: bool = True,
) -> int:
    """Run benchmark ``name`` (or every one in :data:`IN_ALL`); ``duration_s``: the run length
    of plant (simulated s), loop (wall s) and memory (simulated s), None: each one's default;
    ``plots``: write the figures to ``out_dir`` (needs matplotlib)."""
    import importlib

    from ssmp_tools.console import ProgressBar

    selected = list(IN_ALL) if name == "all" else [name]
    results: dict[str, Any] = {"machine": machine()}
    bar = ProgressBar("ssmp bench")
    for done, key in enumerate(selected):
        bar(done / len(selected))
        module_name, runner = BENCHMARKS[key]
        module = importlib.import_module(module_name)
        started = time.perf_counter()
        result = runner(cfg, duration_s)
        result["wall_time_s"] = time.perf_counter() - started
        results[key] = result
        print(f"== {key} ==")
        print(module.format_table(result))
        print()
        if out_dir is not None and plots and hasattr(module, "plot"):
            out_dir.mkdir(parents=True, exist_ok=True)
            try:
                module.plot(result, out_dir / f"{key}.png")
                print(f"wrote {out_dir / f'{key}.png'}")
            except ImportError:
                print(f"({key}: plot skipped, matplotlib is not installed)")
    bar(1.0)
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
        path = out_dir / "benchmarks.json"
        path.write_text(json.dumps(results, indent=2, default=str) + "\n", encoding="utf-8")
        print(f"wrote {path}")
    return 0
