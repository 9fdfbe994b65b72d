"""Real-time settings: each request reports applied or why not; OS calls injected where needed."""

from __future__ import annotations

import errno
import gc
import os
import re
import resource
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

from firmware_py.config import ConfigError, load_config, parse_section, settings_of
from firmware_py.runtime.realtime import (
    MCL_CURRENT,
    MCL_FUTURE,
    NoGcInLoop,
    OsCalls,
    RealtimeConfigError,
    RealtimeRequirementError,
    apply_realtime,
    freeze_gc,
    libc_mlockall,
    requested_settings,
    thaw_gc,
)
from ssmp_config.schema import RealtimeSection

VEHICLE = Path(__file__).resolve().parents[1] / "config" / "vehicle.yaml"
OFF = RealtimeSection(sched_fifo_priority=None, mlockall=False, cpu_affinity=None, gc_freeze=False)


def section(**changes: Any) -> RealtimeSection:
    """The typed section with ``changes`` (a list of CPUs becomes the settings' tuple)."""
    if changes.get("cpu_affinity") is not None:
        changes["cpu_affinity"] = tuple(changes["cpu_affinity"])
    return replace(OFF, **changes)


def refusing(code: int) -> Any:
    def call(*_args: Any) -> None:
        raise OSError(code, os.strerror(code))

    return call


@pytest.fixture
def restore_affinity() -> Iterator[set[int]]:
    before = os.sched_getaffinity(0)
    yield before
    os.sched_setaffinity(0, before)


@pytest.fixture
def restore_gc() -> Iterator[None]:
    enabled = gc.isenabled()
    yield
    gc.unfreeze()
    if enabled:
        gc.enable()
    else:
        gc.disable()


# -- SCHED_FIFO (injected) ----------------------------------------------------------------------


def test_sched_fifo_applied_when_the_os_allows_it() -> None:
    calls: list[tuple[int, int, int]] = []

    def setscheduler(pid: int, policy: int, param: os.sched_param) -> None:
        calls.append((pid, policy, param.sched_priority))

    fake = OsCalls(sched_setscheduler=setscheduler)
    [result] = apply_realtime(section(sched_fifo_priority=80), os_calls=fake)
    assert calls == [(0, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, 80)]
    assert result.name == "sched_fifo_priority"
    assert result.applied
    assert result.message.startswith("SCHED_FIFO priority 80: applied")


def test_sched_fifo_not_permitted_says_what_is_needed_and_what_runs() -> None:
    fake = OsCalls(
        sched_setscheduler=refusing(errno.EPERM),
        sched_getscheduler=lambda _pid: os.SCHED_OTHER,
        getrlimit=lambda _limit: (0, 0),
    )
    [result] = apply_realtime(section(sched_fifo_priority=80), os_calls=fake)
    assert not result.applied
    assert result.message.startswith("SCHED_FIFO priority 80: not permitted (needs CAP_SYS_NICE")
    assert "RLIMIT_RTPRIO is 0" in result.message
    assert result.message.endswith("running SCHED_OTHER)")


def test_sched_fifo_refused_despite_the_rlimit_points_at_the_cgroup() -> None:
    fake = OsCalls(
        sched_setscheduler=refusing(errno.EPERM),
        sched_getscheduler=lambda _pid: os.SCHED_OTHER,
        getrlimit=lambda _limit: (resource.RLIM_INFINITY, resource.RLIM_INFINITY),
    )
    [result] = apply_realtime(section(sched_fifo_priority=80), os_calls=fake)
    assert not result.applied
    assert "although RLIMIT_RTPRIO is unlimited" in result.message
    assert "CONFIG_RT_GROUP_SCHED" in result.message


def test_sched_fifo_other_errors_are_reported() -> None:
    fake = OsCalls(
        sched_setscheduler=refusing(errno.EINVAL), sched_getscheduler=lambda _pid: os.SCHED_BATCH
    )
    [result] = apply_realtime(section(sched_fifo_priority=5), os_calls=fake)
    assert not result.applied
    assert "invalid" in result.message and "running SCHED_BATCH" in result.message


# -- mlockall -------------------------------------------------------------------------------------


def test_mlockall_asks_for_current_and_future_pages() -> None:
    flags: list[int] = []
    [result] = apply_realtime(section(mlockall=True), os_calls=OsCalls(mlockall=flags.append))
    assert flags == [MCL_CURRENT | MCL_FUTURE] == [3]
    assert result.applied and result.name == "mlockall"


@pytest.mark.parametrize(
    ("code", "expected"),
    [
        (errno.EPERM, "not permitted (needs CAP_IPC_LOCK"),
        (errno.ENOMEM, "RLIMIT_MEMLOCK of 65536 bytes is smaller than the process"),
        (errno.EAGAIN, "failed: Resource temporarily unavailable"),
    ],
)
def test_mlockall_errno_becomes_a_message(code: int, expected: str) -> None:
    fake = OsCalls(mlockall=refusing(code), getrlimit=lambda _limit: (65536, 65536))
    [result] = apply_realtime(section(mlockall=True), os_calls=fake)
    assert not result.applied
    assert expected in result.message
    assert result.message.endswith("memory stays pageable")


def test_libc_mlockall_binding_reports_the_c_errno() -> None:
    # mlockall(0) is always EINVAL: the ctypes binding is exercised without locking anything.
    with pytest.raises(OSError) as info:
        libc_mlockall(0)
    assert info.value.errno == errno.EINVAL


# -- CPU affinity (the real OS) ---------------------------------------------------------------


def test_affinity_to_the_current_cpu_set_works(restore_affinity: set[int]) -> None:
    cpus = sorted(restore_affinity)
    [result] = apply_realtime(section(cpu_affinity=cpus))
    assert result.applied, result.message
    assert os.sched_getaffinity(0) == set(cpus)


def test_affinity_to_one_allowed_cpu_pins_the_thread(restore_affinity: set[int]) -> None:
    cpu = max(restore_affinity)
    [result] = apply_realtime(section(cpu_affinity=[cpu]))
    assert result.applied
    assert os.sched_getaffinity(0) == {cpu}


def test_affinity_to_a_missing_cpu_is_refused_and_changes_nothing(
    restore_affinity: set[int],
) -> None:
    missing = max(restore_affinity) + 1000
    [result] = apply_realtime(section(cpu_affinity=[missing]))
    assert not result.applied
    assert result.message.startswith(f"CPU affinity {missing}: CPU {missing} not available")
    assert os.sched_getaffinity(0) == restore_affinity


def test_affinity_partly_outside_the_cpuset_is_not_applied() -> None:
    mask: set[int] = {0, 1}

    def setaffinity(_pid: int, cpus: list[int]) -> None:
        mask.clear()
        mask.update(c for c in cpus if c < 2)  # the kernel keeps the CPUs that exist

    fake = OsCalls(sched_getaffinity=lambda _pid: set(mask), sched_setaffinity=setaffinity)
    [result] = apply_realtime(section(cpu_affinity=[1, 7]), os_calls=fake)
    assert not result.applied
    assert result.message == "CPU affinity 1,7: only CPU 1 available; running on CPUs 1"


def test_affinity_may_leave_the_inherited_mask(restore_affinity: set[int]) -> None:
    if len(restore_affinity) < 2:
        pytest.skip("needs two CPUs")
    first, second = sorted(restore_affinity)[:2]
    os.sched_setaffinity(0, {first})  # e.g. systemd's CPUAffinity= for every other service
    [result] = apply_realtime(section(cpu_affinity=[second]))
    assert result.applied, result.message
    assert os.sched_getaffinity(0) == {second}


def test_affinity_refused_by_the_os() -> None:
    fake = OsCalls(sched_getaffinity=lambda _pid: {0, 1}, sched_setaffinity=refusing(errno.EPERM))
    [result] = apply_realtime(section(cpu_affinity=[1]), os_calls=fake)
    assert not result.applied
    assert result.message == "CPU affinity 1: not permitted; still on CPUs 0,1"


# -- GC -------------------------------------------------------------------------------------------


def test_gc_freeze_disables_collection_and_thaw_restores_it(restore_gc: None) -> None:
    gc.enable()
    [result] = apply_realtime(section(gc_freeze=True))
    assert result.applied and result.name == "gc_freeze"
    assert not gc.isenabled()
    assert gc.get_freeze_count() > 0
    pattern = r"gc: collected \d+ objects, froze \d+, automatic GC disabled"
    assert re.fullmatch(pattern, result.message)
    thaw_gc()
    assert gc.isenabled()
    assert gc.get_freeze_count() == 0


def test_thaw_can_leave_the_gc_disabled(restore_gc: None) -> None:
    freeze_gc()
    thaw_gc(enable=False)
    assert not gc.isenabled() and gc.get_freeze_count() == 0


def test_no_gc_in_loop_counts_collections_while_active(restore_gc: None) -> None:
    guard = NoGcInLoop()
    with guard:
        gc.collect()
        gc.collect(0)
    gc.collect()  # after the guard: not counted
    assert guard.collections == 2
    assert not guard.active


def test_no_gc_in_loop_sees_none_once_the_gc_is_frozen(restore_gc: None) -> None:
    freeze_gc()
    with NoGcInLoop() as guard:
        for _ in range(20000):
            cycle: list[Any] = []
            cycle.append(cycle)  # garbage that would trigger collections with the GC enabled
    assert guard.collections == 0
    thaw_gc()
    gc.collect()


def test_no_gc_in_loop_removes_its_callback(restore_gc: None) -> None:
    before = len(gc.callbacks)
    guard = NoGcInLoop().start()
    guard.start()
    assert len(gc.callbacks) == before + 1
    guard.stop()
    guard.stop()
    assert len(gc.callbacks) == before


# -- requests, results and `required` -----------------------------------------------------------


def test_only_requested_settings_give_results_in_a_fixed_order(restore_gc: None) -> None:
    assert apply_realtime(OFF) == []
    mask = {0, 1}
    fake = OsCalls(
        sched_setscheduler=lambda *_a: None,
        mlockall=lambda _flags: None,
        sched_getaffinity=lambda _pid: set(mask),
        sched_setaffinity=lambda _pid, cpus: mask.intersection_update(cpus),
    )
    every = section(sched_fifo_priority=80, mlockall=True, cpu_affinity=[1], gc_freeze=True)
    results = apply_realtime(every, os_calls=fake)
    names = [r.name for r in results]
    assert names == ["sched_fifo_priority", "mlockall", "cpu_affinity", "gc_freeze"]
    assert all(r.applied and not r.required for r in results)


def test_required_failure_raises_after_trying_everything() -> None:
    applied: list[str] = []
    fake = OsCalls(
        sched_setscheduler=refusing(errno.EPERM),
        sched_getscheduler=lambda _pid: os.SCHED_OTHER,
        getrlimit=lambda _limit: (0, 0),
        mlockall=lambda _flags: applied.append("mlockall"),
    )
    request = section(sched_fifo_priority=80, mlockall=True)
    with pytest.raises(RealtimeRequirementError) as info:
        apply_realtime(request, required=True, os_calls=fake)
    assert applied == ["mlockall"]
    assert str(info.value).startswith(
        "required real-time setting failed: SCHED_FIFO priority 80: not permitted"
    )
    assert [(r.name, r.applied, r.required) for r in info.value.results] == [
        ("sched_fifo_priority", False, True),
        ("mlockall", True, True),
    ]


def test_required_names_select_which_failures_stop_the_start() -> None:
    fake = OsCalls(
        sched_setscheduler=refusing(errno.EPERM),
        sched_getscheduler=lambda _pid: os.SCHED_OTHER,
        mlockall=lambda _flags: None,
    )
    request = section(sched_fifo_priority=80, mlockall=True)
    results = apply_realtime(request, required={"mlockall"}, os_calls=fake)
    assert [(r.applied, r.required) for r in results] == [(False, False), (True, True)]
    with pytest.raises(RealtimeRequirementError):
        apply_realtime(request, required={"sched_fifo_priority"}, os_calls=fake)
    with pytest.raises(RealtimeConfigError, match="'gc' is not a real-time setting"):
        apply_realtime(request, required={"gc"}, os_calls=fake)


@pytest.mark.parametrize(
    ("bad", "message"),
    [
        ({"sched_fifo": 80}, r"runtime\.realtime\.sched_fifo: unknown key"),
        ({"sched_fifo_priority": 0}, r"sched_fifo_priority: must be in \[1, 99\], got 0"),
        ({"sched_fifo_priority": 100}, r"got 100"),
        ({"sched_fifo_priority": True}, r"got True"),
        ({"sched_fifo_priority": "80"}, r"got '80'"),
        ({"mlockall": "yes"}, r"runtime\.realtime\.mlockall: must be true or false, got 'yes'"),
        ({"cpu_affinity": []}, r"cpu_affinity: must be a non-empty list"),
        ({"cpu_affinity": "1"}, r"cpu_affinity: must be a non-empty list"),
        ({"cpu_affinity": [1, -1]}, r"cpu_affinity\[1\]: must be a CPU number >= 0, got -1"),
    ],
)
def test_malformed_sections_are_one_line_errors(bad: dict[str, Any], message: str) -> None:
    with pytest.raises(ConfigError, match=message) as info:
        parse_section(RealtimeSection, bad, "runtime.realtime")
    assert "\n" not in str(info.value)


def test_the_vehicle_config_requests_all_four_settings() -> None:
    cfg = load_config(VEHICLE)
    section = settings_of(cfg).runtime.realtime
    assert requested_settings(section) == (
        "sched_fifo_priority",
        "mlockall",
        "cpu_affinity",
        "gc_freeze",
    )
    assert section.cpu_affinity == (1,)
