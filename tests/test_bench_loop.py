"""The real-time loop benchmark's harness (not its figures: timing is for `ssmp bench loop`)."""

from __future__ import annotations

from collections.abc import Callable

import can
import pytest

from ssmp_tools.benchmarks import bench_loop


@pytest.mark.parametrize(
    ("transport", "measurement"),
    [
        ("thread", "current_cycle"),
        ("thread", "previous_cycle"),
        ("process", "current_cycle"),
        ("process", "previous_cycle"),
        ("multicast", "current_cycle"),
    ],
)
def test_a_short_run_reports_every_figure(
    transport: str, measurement: str, udp_multicast_bus: Callable[[str, int], can.BusABC]
) -> None:
    if transport == "multicast":
        udp_multicast_bus(bench_loop.UDP_GROUP, 43999)  # skips where multicast cannot open
    result = bench_loop.loop_run(
        200.0, 1.0, gc_control=True, fifo=False, transport=transport, measurement=measurement
    )
    assert result["transport"] == transport and not result.get("skipped")
    assert result["measurement"] == measurement
    assert isinstance(result["faults"], list)  # a slow CI machine may fault: not asserted
    assert result["cpu_share"]["firmware"] > 0.0
    if transport in ("process", "multicast"):
        assert result["cpu_share"]["plant"] > 0.0
    else:
        assert result["cpu_share"]["plant"] is None  # the plant thread is in the firmware's
    assert result["ticks"] > 50  # RUNNING ticks of a 1 s run at 200 Hz (start-up excluded)
    for figure in ("lateness", "compute", "encoder_to_torque"):
        assert set(result[figure]) == {"p50_us", "p99_us", "p999_us", "max_us"}
        assert 0.0 < result[figure]["p50_us"] <= result[figure]["max_us"]
    machine, versus = result["machine"], result["vs_machine"]  # measured right after the run
    assert machine is not None and machine["rate_hz"] == 200.0 and machine["samples"] > 100
    assert versus["p999_ratio"] == pytest.approx(result["lateness"]["p999_us"] / machine["p999_us"])
    assert versus["machine_late_by_a_period"] == machine["late_by_a_period"]
    table = bench_loop.format_table(
        {"duration_s": 1.0, "runs": [result], "targets": bench_loop.TARGETS}
    )
    assert f"| {transport} | 200 | yes | no | {measurement} |" in table


def test_an_unknown_transport_is_refused() -> None:
    with pytest.raises(ValueError, match="transport must be one of thread, process"):
        bench_loop.loop_run(200.0, 1.0, gc_control=False, fifo=False, transport="pigeon")


def test_the_table_says_what_ended_each_run() -> None:
    assert bench_loop._ended_by([]) == "duration"
    assert (
        bench_loop._ended_by(["FAULT at t = 33.356 s: encoder_silent (encoder 1 silent for 20 ms)"])
        == "encoder_silent at 33 s"
    )


def test_steal_time_is_read_from_proc_stat_or_reported_missing(tmp_path) -> None:
    stat = tmp_path / "stat"
    stat.write_text("cpu  100 0 50 1000 3 0 7 250 0 0\ncpu0 1 2 3\n", encoding="ascii")
    import os

    assert bench_loop.steal_s(stat) == 250 / os.sysconf("SC_CLK_TCK")
    assert bench_loop.steal_s(tmp_path / "missing") is None
    stat.write_text("cpu  100 0 50\n", encoding="ascii")  # an old kernel: no steal field
    assert bench_loop.steal_s(stat) is None


def test_the_transport_floor_times_both_sides_of_a_tick_of_frames(
    udp_multicast_bus: Callable[[str, int], can.BusABC],
) -> None:
    udp_multicast_bus(bench_loop.UDP_GROUP, 43998)  # skips where multicast cannot open
    floors = [
        bench_loop.transport_floor(ticks=50, port=43997, transport="multicast"),
        bench_loop.transport_floor(ticks=50, transport="process"),
    ]
    for floor in floors:
        assert floor["frames_out"] == len(bench_loop.FIRMWARE_FRAMES_OUT) == 4
        assert floor["frames_in"] == len(bench_loop.FIRMWARE_FRAMES_IN) == 7
        assert floor["firmware_us_per_tick"] > 0.0 and floor["plant_us_per_tick"] > 0.0
    assert [floor["transport"] for floor in floors] == [
        "multicast (udp_multicast)",
        "process (udp_loopback)",
    ]
    table = bench_loop.format_table(
        {"duration_s": 1.0, "runs": [], "targets": {}, "transport_floors": floors}
    )
    for floor in floors:
        assert f"floor of {floor['transport']}" in table
        assert f"firmware {floor['firmware_us_per_tick']:.0f} µs" in table


def test_the_socketcan_floor_is_one_line_where_the_interface_cannot_open() -> None:
    floor = bench_loop.transport_floor(ticks=5, socketcan="ssmp-no-such-can")
    assert set(floor) == {"skipped"}
    assert floor["skipped"].startswith("socketcan ssmp-no-such-can unavailable here: ")
