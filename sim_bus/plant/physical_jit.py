"""The physical plant's period compiled to machine code by numba (``pip install .[fast]``).

Optional, simulator only: the firmware never imports it. :func:`compile_jit_advance` takes the
same generated source as the scalar path (:mod:`sim_bus.plant.physical_scalar`, tuple form),
writes it to a file in the cache directory (``SSMP_JIT_CACHE_DIR``, default
``~/.cache/ssmp-jit``; the file name is a hash of the source, so each parameter set has its
own) and compiles it with ``numba.njit(cache=True)``, so the machine code is reused by later
processes with the same parameters. Costs and break-even: docs/performance.md.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import sys
from pathlib import Path
from typing import Any

from sim_bus.plant.physical_dynamics import PhysicalDynamics
from sim_bus.plant.physical_scalar import Advance, advance_source

CACHE_ENV = "SSMP_JIT_CACHE_DIR"


class JitUnavailable(RuntimeError):
    """numba is not installed (``pip install .[fast]``)."""


def jit_available() -> bool:
    """True if numba can be imported."""
    return importlib.util.find_spec("numba") is not None


def cache_dir() -> Path:
    """Where generated sources and numba's cache go."""
    configured = os.environ.get(CACHE_ENV)
    return Path(configured) if configured else Path.home() / ".cache" / "ssmp-jit"


_PRELUDE = """from math import tanh as _tanh, sqrt as _sqrt, cos as _cos, sin as _sin
import numba

_min = min
_max = max


@numba.njit(cache=True)
"""


def compile_jit_advance(dynamics: PhysicalDynamics) -> Advance:
    """``advance`` of ``dynamics`` compiled by numba (the same signature and floats as the
    scalar path, within the 1e-9 of its test); :class:`JitUnavailable` without numba."""
    if not jit_available():
        raise JitUnavailable("integrator 'jit' needs numba: pip install 'ssmp[fast]'")
    source = _PRELUDE + advance_source(dynamics, tuple_state=True) + "\n"
    digest = hashlib.sha256(source.encode()).hexdigest()[:16]
    directory = cache_dir()
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"ssmp_physical_{digest}.py"
    if not path.exists():
        partial = path.with_suffix(f".{os.getpid()}.tmp")
        partial.write_text(source, encoding="utf-8")
        partial.replace(path)  # atomic: concurrent processes never read half a file
    name = f"ssmp_physical_{digest}"
    module: Any = sys.modules.get(name)
    if module is None:
        spec = importlib.util.spec_from_file_location(name, path)
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module  # numba's cache re-imports the module by name on load
        spec.loader.exec_module(module)
    jitted = module.advance

    def advance(
        state: Any,
        applied1: float,
        applied4: float,
        command1: float,
        command4: float,
        decay_half: float,
        decay_full: float,
        h: float,
        substeps: int,
    ) -> tuple[list[float], float, float]:
        new_state, end1, end4 = jitted(
            tuple(state),
            applied1,
            applied4,
            command1,
            command4,
            decay_half,
            decay_full,
            h,
            substeps,
        )
        return list(new_state), end1, end4

    return advance
