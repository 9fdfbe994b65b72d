"""Optional real-time settings for the control-loop thread, each reporting what happened.

``runtime.realtime`` asks for up to four things; :func:`apply_realtime` tries each requested one
and returns one :class:`RealtimeResult` per request (applied or not, and why, in one line).
Nothing here exits the process: with ``required`` the caller gets
:class:`RealtimeRequirementError` carrying every result, and decides.

On Linux the scheduling policy and the CPU affinity belong to a *thread*: call
:func:`apply_realtime` from the thread that runs the loop.  Threads started afterwards inherit both
(the telemetry writer lowers its own policy back to SCHED_OTHER).  ``mlockall`` and the GC settings
are process-wide.

The OS calls are injected through :class:`OsCalls`, so both the permitted and the refused path
of every setting can be tested deterministically.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import gc
import os
import resource
from collections.abc import Callable, Collection, Iterable
from dataclasses import dataclass, replace
from typing import Any

from ssmp_config.schema import RealtimeSection

SETTINGS = ("sched_fifo_priority", "mlockall", "cpu_affinity", "gc_freeze")

# <sys/mman.h> on Linux for x86, ARM, RISC-V (alpha, powerpc and sparc use other values).
MCL_CURRENT = 1
MCL_FUTURE = 2

_POLICY_NAMES = {
    getattr(os, name): name
    for name in ("SCHED_OTHER", "SCHED_BATCH", "SCHED_IDLE", "SCHED_FIFO", "SCHED_RR")
    if hasattr(os, name)
}


class RealtimeConfigError(ValueError):
    """A caller asked for an unknown setting (``required``); the message names it."""


@dataclass(frozen=True, slots=True)
class RealtimeResult:
    """Outcome of one requested setting: ``name`` is its config key, ``message`` one line."""

    name: str
    applied: bool
    message: str
    required: bool = False


class RealtimeRequirementError(RuntimeError):
    """A setting the caller marked required was not applied; ``results`` holds all outcomes."""

    def __init__(self, results: list[RealtimeResult]) -> None:
        self.results = results
        failed = [r for r in results if r.required and not r.applied]
        summary = "; ".join(r.message for r in failed)
        super().__init__(f"required real-time setting failed: {summary}")


def libc_mlockall(flags: int) -> None:
    """mlockall(2) through ctypes; raises OSError with the C errno on failure."""
    libc = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
    if libc.mlockall(ctypes.c_int(flags)) != 0:
        code = ctypes.get_errno()
        raise OSError(code, os.strerror(code))


@dataclass(frozen=True)
class OsCalls:
    """The operating-system functions used here (replace any of them in tests)."""

    sched_setscheduler: Callable[[int, int, Any], None] = os.sched_setscheduler
    sched_getscheduler: Callable[[int], int] = os.sched_getscheduler
    sched_setaffinity: Callable[[int, Iterable[int]], None] = os.sched_setaffinity
    sched_getaffinity: Callable[[int], set[int]] = os.sched_getaffinity
    mlockall: Callable[[int], None] = libc_mlockall
    getrlimit: Callable[[int], tuple[int, int]] = resource.getrlimit


def requested_settings(section: RealtimeSection) -> tuple[str, ...]:
    """Config keys of the settings ``section`` asks for (None / False: not), in SETTINGS order."""
    asked = {
        "sched_fifo_priority": section.sched_fifo_priority is not None,
        "mlockall": section.mlockall,
        "cpu_affinity": section.cpu_affinity is not None,
        "gc_freeze": section.gc_freeze,
    }
    return tuple(name for name in SETTINGS if asked[name])


def apply_realtime(
    section: RealtimeSection,
    *,
    required: bool | Collection[str] = False,
    os_calls: OsCalls | None = None,
) -> list[RealtimeResult]:
    """Apply every requested setting of the typed section (``runtime.realtime`` or
    ``sim.realtime``, validated at load); one result per request, in SETTINGS order.

    ``required``: True (every requested setting) or a collection of config keys.  If any required
    setting was not applied, :class:`RealtimeRequirementError` is raised after all were tried.
    """
    requested = requested_settings(section)
    calls = os_calls or OsCalls()
    if isinstance(required, bool):
        must = set(requested) if required else set()
    else:
        must = set(required)
        unknown = sorted(must - set(SETTINGS))
        if unknown:
            raise RealtimeConfigError(
                f"required: {unknown[0]!r} is not a real-time setting "
                f"(known: {', '.join(SETTINGS)})"
            )
    results: list[RealtimeResult] = []
    for name in requested:
        if name == "sched_fifo_priority":
            assert section.sched_fifo_priority is not None
            outcome = set_sched_fifo(section.sched_fifo_priority, calls)
        elif name == "mlockall":
            outcome = lock_memory(calls)
        elif name == "cpu_affinity":
            assert section.cpu_affinity is not None
            outcome = set_cpu_affinity(section.cpu_affinity, calls)
        else:
            outcome = freeze_gc()
        results.append(replace(outcome, required=name in must))
    if any(r.required and not r.applied for r in results):
        raise RealtimeRequirementError(results)
    return results


# -- the individual settings ----------------------------------------------------------------------


def _policy_name(calls: OsCalls) -> str:
    try:
        policy = calls.sched_getscheduler(0)
    except OSError:
        return "an unknown policy"
    return _POLICY_NAMES.get(policy & ~getattr(os, "SCHED_RESET_ON_FORK", 0), f"policy {policy}")


def _soft_limit(calls: OsCalls, limit: int) -> int | None:
    """The soft resource limit (``resource.RLIM_INFINITY`` when unlimited), None if unreadable."""
    try:
        soft, _hard = calls.getrlimit(limit)
    except (OSError, ValueError):
        return None
    return soft


def _limit_text(soft: int | None) -> str:
    if soft is None:
        return "unknown"
    return "unlimited" if soft == resource.RLIM_INFINITY else str(soft)


def set_sched_fifo(priority: int, calls: OsCalls | None = None) -> RealtimeResult:
    """SCHED_FIFO at ``priority`` (1..99) for the calling thread, with SCHED_RESET_ON_FORK: a
    process it starts (``ssmp sim --bus`` starts ``ssmp plant``) does not inherit the real-time
    policy and asks for its own (``sim.realtime``)."""
    calls = calls or OsCalls()
    what = f"SCHED_FIFO priority {priority}"
    try:
        calls.sched_setscheduler(
            0, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, os.sched_param(priority)
        )
    except OSError as exc:
        running = _policy_name(calls)
        if exc.errno == errno.EPERM:
            rtprio = _soft_limit(calls, resource.RLIMIT_RTPRIO)
            if rtprio is not None and (rtprio == resource.RLIM_INFINITY or rtprio >= priority):
                why = (
                    f"not permitted although RLIMIT_RTPRIO is {_limit_text(rtprio)} (a cgroup "
                    f"without real-time runtime, CONFIG_RT_GROUP_SCHED, refuses it); "
                    f"running {running}"
                )
            else:
                why = (
                    f"not permitted (needs CAP_SYS_NICE or root with RLIMIT_RTPRIO >= "
                    f"{priority}, RLIMIT_RTPRIO is {_limit_text(rtprio)}; running {running})"
                )
        elif exc.errno == errno.EINVAL:
            why = f"rejected as invalid by the kernel; running {running}"
        else:
            why = f"failed: {exc.strerror or exc}; running {running}"
        return RealtimeResult("sched_fifo_priority", False, f"{what}: {why}")
    return RealtimeResult("sched_fifo_priority", True, f"{what}: applied to the loop thread")


def lock_memory(calls: OsCalls | None = None) -> RealtimeResult:
    """mlockall(MCL_CURRENT | MCL_FUTURE): no page faults to disk for this process."""
    calls = calls or OsCalls()
    what = "mlockall(MCL_CURRENT|MCL_FUTURE)"
    try:
        calls.mlockall(MCL_CURRENT | MCL_FUTURE)
    except OSError as exc:
        memlock = _limit_text(_soft_limit(calls, resource.RLIMIT_MEMLOCK))
        if exc.errno == errno.EPERM:
            why = f"not permitted (needs CAP_IPC_LOCK or RLIMIT_MEMLOCK > 0, which is {memlock})"
        elif exc.errno == errno.ENOMEM:
            why = (
                f"RLIMIT_MEMLOCK of {memlock} bytes is smaller than the process "
                "(set LimitMEMLOCK=infinity or grant CAP_IPC_LOCK)"
            )
        elif exc.errno == errno.EINVAL:
            why = "flags rejected by the kernel (unsupported architecture constants?)"
        else:
            why = f"failed: {exc.strerror or exc}"
        return RealtimeResult("mlockall", False, f"{what}: {why}; memory stays pageable")
    return RealtimeResult("mlockall", True, f"{what}: applied; memory locked")


def _cpu_list(cpus: Iterable[int]) -> str:
    return ",".join(str(c) for c in sorted(cpus)) or "none"


def set_cpu_affinity(cpus: Iterable[int], calls: OsCalls | None = None) -> RealtimeResult:
    """Pin the calling thread to ``cpus``; applied only if the thread ends up on exactly those.

    The kernel drops CPUs that are offline or outside the cgroup's cpuset; none left is EINVAL.
    """
    calls = calls or OsCalls()
    wanted = sorted(set(cpus))
    what = f"CPU affinity {_cpu_list(wanted)}"
    try:
        before = _cpu_list(calls.sched_getaffinity(0))
    except OSError:
        before = "unknown"
    try:
        calls.sched_setaffinity(0, wanted)
    except OSError as exc:
        if exc.errno == errno.EINVAL:
            why = f"CPU {_cpu_list(wanted)} not available (offline or outside the cpuset)"
        elif exc.errno == errno.EPERM:
            why = "not permitted"
        else:
            why = f"failed: {exc.strerror or exc}"
        return RealtimeResult("cpu_affinity", False, f"{what}: {why}; still on CPUs {before}")
    try:
        after = set(calls.sched_getaffinity(0))
    except OSError as exc:
        return RealtimeResult(
            "cpu_affinity", False, f"{what}: set, but cannot read it back: {exc.strerror or exc}"
        )
    if after != set(wanted):
        return RealtimeResult(
            "cpu_affinity",
            False,
            f"{what}: only CPU {_cpu_list(after)} available; running on CPUs {_cpu_list(after)}",
        )
    return RealtimeResult("cpu_affinity", True, f"{what}: applied to the loop thread")


def freeze_gc() -> RealtimeResult:
    """Collect once, move every object to the permanent generation, disable automatic GC.

    Undo with :func:`thaw_gc`.  Cyclic garbage made afterwards is never reclaimed: the loop
    must not create reference cycles (watch it with :class:`NoGcInLoop`).
    """
    collected = gc.collect()
    gc.freeze()
    gc.disable()
    return RealtimeResult(
        "gc_freeze",
        True,
        f"gc: collected {collected} objects, froze {gc.get_freeze_count()}, automatic GC disabled",
    )


def thaw_gc(enable: bool = True) -> None:
    """Undo :func:`freeze_gc`: frozen objects become collectable again; re-enable GC if asked."""
    gc.unfreeze()
    if enable:
        gc.enable()


# -- watching for collections in the loop ---------------------------------------------------------


class NoGcInLoop:
    """Counts garbage collections (process-wide, any thread) while active, via ``gc.callbacks``.

    With :func:`freeze_gc` applied there should be none; any that happen (an explicit
    ``gc.collect()``, a library re-enabling the GC) show in :attr:`collections`.  Use as a
    context manager around the loop, or call :meth:`start` / :meth:`stop`.
    """

    def __init__(self) -> None:
        self.collections = 0  # collections seen so far, all generations
        self._active = False

    def _callback(self, phase: str, info: dict[str, int]) -> None:
        if phase == "stop":
            self.collections += 1

    @property
    def active(self) -> bool:
        return self._active

    def start(self) -> NoGcInLoop:
        """Begin counting (idempotent)."""
        if not self._active:
            gc.callbacks.append(self._callback)
            self._active = True
        return self

    def stop(self) -> None:
        """Stop counting; the count so far stays readable (idempotent)."""
        if self._active:
            gc.callbacks.remove(self._callback)
            self._active = False

    def __enter__(self) -> NoGcInLoop:
        return self.start()

    def __exit__(self, *exc_info: object) -> None:
        self.stop()
