"""``ssmp plant``: the simulator alone on a bus, in real time (the HIL peer of ``ssmp run``).

Prints ``READY plant CHANNEL`` on stdout once it listens (the ready handshake: callers wait for
the line, never sleep-and-hope); SIGTERM/SIGINT end it cleanly with exit code 0 after writing the
truth log (``sim.truth_log``) if one is configured.
"""

from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Mapping
from typing import Any

from firmware_py.config import Settings, settings_of, trajectory_section
from firmware_py.runtime.buses import bus_section, open_node_bus
from firmware_py.runtime.realtime import apply_realtime
from firmware_py.trajectory import make_trajectory
from hal.clock import RealClock
from sim_bus.node import SIMULATED_NODES
from ssmp_tools.simulation import build_plant, initial_pose, simulator_node


def run_plant(cfg: Settings | Mapping[str, Any], bus_spec: str | None = None) -> int:
    """Serve the plant of ``cfg`` on ``bus_spec`` (default: the config's bus) until a signal."""
    conf = settings_of(cfg)
    plant = build_plant(conf)
    trajectory = make_trajectory(trajectory_section(conf))
    plant.reset(*initial_pose(trajectory, conf.sim.initial_offset))
    section = bus_section(conf, bus_spec)
    stop = threading.Event()

    def on_signal(signum: int, frame: object) -> None:
        stop.set()

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        with open_node_bus(conf, section, SIMULATED_NODES) as bus:
            node = simulator_node(conf, plant, bus, RealClock())
            for result in apply_realtime(conf.sim.realtime):
                state = "applied" if result.applied else "not applied"
                print(f"ssmp plant: {result.name} {state}: {result.message}", file=sys.stderr)

            def ready() -> None:
                print(f"READY plant {section.channel}", flush=True)

            try:
                node.run_realtime(stop, ready)
            finally:
                node.close()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    print(f"ssmp plant: stopped after {node.time:.3f} s simulated", file=sys.stderr)
    return 0
