"""Tests of firmware_py.trajectory: analytic derivatives, unicycle consistency, files, factory."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_py.config import ConfigError, parse_section
from firmware_py.trajectory import (
    Circle,
    CommandLimits,
    Figure8,
    Square,
    Trajectory,
    TrajectoryError,
    TrajectoryParameterError,
    WaypointTrajectory,
    make_trajectory,
    natural_cubic_coefficients,
    wrap_angle,
)
from ssmp_config.schema import TrajectorySection

STEP = 1e-4  # s, central-difference step
PROPERTY = settings(max_examples=60, deadline=None)


# ---------------------------------------------------------------------------------------------
# helpers


def central_differences(trajectory: Trajectory, t: float) -> dict[str, float]:
    """Numerical time derivatives of x, y, phi (unwrapped across ±pi), v and omega at t."""
    before, after = trajectory.sample(t - STEP), trajectory.sample(t + STEP)
    scale = 2.0 * STEP
    return {
        "x": (after.x - before.x) / scale,
        "y": (after.y - before.y) / scale,
        "phi": wrap_angle(after.phi - before.phi) / scale,
        "v": (after.v - before.v) / scale,
        "omega": (after.omega - before.omega) / scale,
    }


def assert_derivatives_match(trajectory: Trajectory, t: float, tolerance: float) -> None:
    """Analytic v, omega, v_dot, omega_dot and the unicycle velocity against finite differences."""
    sample = trajectory.sample(t)
    numeric = central_differences(trajectory, t)
    expected = {
        "x": sample.v * math.cos(sample.phi),
        "y": sample.v * math.sin(sample.phi),
        "phi": sample.omega,
        "v": sample.v_dot,
        "omega": sample.omega_dot,
    }
    for key, value in expected.items():
        assert numeric[key] == pytest.approx(value, rel=tolerance, abs=tolerance), (key, t)


def times_inside_pieces(breakpoints: list[float], laps: int = 3) -> st.SearchStrategy[float]:
    """Times at least 1 % of a piece away from every breakpoint (piece ends), over some laps.

    ``breakpoints`` are the piece boundaries of one lap, starting at 0 and ending at the period.
    """
    period = breakpoints[-1]
    pieces = [(a, b) for a, b in itertools.pairwise(breakpoints) if b > a]

    def build(lap: int, piece: int, fraction: float) -> float:
        start, end = pieces[piece]
        return lap * period + start + fraction * (end - start)

    return st.builds(
        build,
        st.integers(0, laps - 1),
        st.integers(0, len(pieces) - 1),
        st.floats(0.01, 0.99),
    )


def square_breakpoints(square: Square) -> list[float]:
    """Switching instants of one lap, computed here from the parameters (independently)."""
    side, speed = square.side, square.speed
    if square.corner == "round":
        r = square.corner_radius
        per_side = [(side - 2.0 * r) / speed, (math.pi / 2.0) * r / speed]
    elif square.corner == "stop-and-turn":
        per_side = [side / speed, (math.pi / 2.0) / square.turn_rate]
    else:
        per_side = [side / speed]
    instants = [0.0]
    for _ in range(4):
        for duration in per_side:
            instants.append(instants[-1] + duration)
    return instants


def write_csv(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


def smooth_waypoint_rows() -> str:
    """Waypoints of a gently curving path sampled at uneven times (s, m)."""
    times = [0.0, 1.0, 2.5, 3.5, 5.0, 6.0, 8.0, 9.0]
    rows = ["t,x,y"]
    for t in times:
        rows.append(f"{t},{1.0 * t},{2.0 * math.sin(0.4 * t)}")
    return "\n".join(rows) + "\n"


@pytest.fixture(scope="module")
def spline(tmp_path_factory: pytest.TempPathFactory) -> WaypointTrajectory:
    path = write_csv(tmp_path_factory.mktemp("wp") / "smooth.csv", smooth_waypoint_rows())
    return WaypointTrajectory.from_csv(path)


ROUND_SQUARE = Square(side=8.0, speed=0.8, corner="round", corner_radius=1.5, start=(1.0, -2.0))
STOP_SQUARE = Square(side=6.0, speed=1.2, corner="stop-and-turn", turn_rate=0.7, direction=-1)
SMOOTH_CASES: list[tuple[str, Trajectory, float]] = [
    ("circle-ccw", Circle(), 1e-6),
    (
        "circle-cw",
        Circle(radius=3.0, angular_rate=0.4, centre=(2.0, -1.0), direction=-1, start_angle=2.0),
        1e-6,
    ),
    ("figure8", Figure8(size=6.0, period=40.0), 1e-6),
    ("figure8-fast", Figure8(size=2.0, period=8.0, centre=(1.0, 1.0)), 1e-5),
]


# ---------------------------------------------------------------------------------------------
# analytic derivatives and unicycle consistency


@pytest.mark.parametrize(("label", "trajectory", "tolerance"), SMOOTH_CASES)
@PROPERTY
@given(t=st.floats(min_value=2 * STEP, max_value=500.0))
def test_smooth_derivatives_match_finite_differences(
    label: str, trajectory: Trajectory, tolerance: float, t: float
) -> None:
    assert_derivatives_match(trajectory, t, tolerance)


@pytest.mark.parametrize("square", [ROUND_SQUARE, STOP_SQUARE], ids=["round", "stop-and-turn"])
@PROPERTY
@given(data=st.data())
def test_admissible_square_derivatives_inside_pieces(square: Square, data: st.DataObject) -> None:
    t = data.draw(times_inside_pieces(square_breakpoints(square)))
    assert_derivatives_match(square, t, 1e-6)


@PROPERTY
@given(data=st.data())
def test_spline_derivatives_between_knots(spline: WaypointTrajectory, data: st.DataObject) -> None:
    t = data.draw(times_inside_pieces(list(spline.times), laps=1))
    assert_derivatives_match(spline, t, 1e-5)


def test_admissible_trajectories_declare_it(spline: WaypointTrajectory) -> None:
    for _, trajectory, _ in SMOOTH_CASES:
        assert trajectory.admissible()
    assert ROUND_SQUARE.admissible() and STOP_SQUARE.admissible()
    assert spline.admissible()
    for trajectory in (Circle(), Figure8(), Square(), spline):
        assert isinstance(trajectory, Trajectory)


@PROPERTY
@given(t=st.floats(min_value=0.0, max_value=1e4))
def test_every_heading_is_wrapped(t: float) -> None:
    for trajectory in (Circle(start_angle=3.0), Figure8(), ROUND_SQUARE, STOP_SQUARE, Square()):
        phi = trajectory.sample(t).phi
        assert -math.pi < phi <= math.pi


# ---------------------------------------------------------------------------------------------
# circle


@PROPERTY
@given(t=st.floats(min_value=0.0, max_value=1e3))
def test_circle_stays_on_circle_with_tangent_heading(t: float) -> None:
    circle = Circle(radius=4.0, angular_rate=0.25, centre=(1.0, 2.0), direction=-1)
    sample = circle.sample(t)
    radial = (sample.x - 1.0, sample.y - 2.0)
    assert math.hypot(*radial) == pytest.approx(4.0, rel=1e-12)
    # clockwise: the heading is the radial direction rotated by -90 degrees
    assert wrap_angle(math.atan2(radial[1], radial[0]) - math.pi / 2 - sample.phi) == (
        pytest.approx(0.0, abs=1e-9)
    )
    assert sample.v == pytest.approx(1.0) and sample.omega == pytest.approx(-0.25)


def test_paper_circle() -> None:
    circle = Circle()
    start = circle.sample(0.0)
    assert (start.x, start.y, start.phi) == pytest.approx((10.0, 0.0, math.pi / 2))
    assert (start.v, start.omega, start.v_dot, start.omega_dot) == (1.0, 0.1, 0.0, 0.0)
    quarter = circle.sample(circle.period_s / 4)
    assert (quarter.x, quarter.y) == pytest.approx((0.0, 10.0), abs=1e-9)
    assert circle.duration_s is None


# ---------------------------------------------------------------------------------------------
# square


@pytest.mark.parametrize("direction", [1, -1])
def test_jump_square_heading_jumps_at_corners(direction: int) -> None:
    square = Square(side=10.0, speed=2.0, start_heading=0.3, direction=direction)
    assert not square.admissible()
    leg = 10.0 / 2.0
    for corner in range(1, 8):
        before = square.sample(corner * leg - 1e-6)
        after = square.sample(corner * leg + 1e-6)
        assert wrap_angle(after.phi - before.phi) == pytest.approx(direction * math.pi / 2)
        assert math.hypot(after.x - before.x, after.y - before.y) < 1e-5
        assert before.omega == 0.0 and after.omega == 0.0
        assert before.v == 2.0 and after.v == 2.0


def test_jump_square_covers_perimeter_in_four_sides_over_speed() -> None:
    square = Square(side=5.0, speed=0.5, start=(1.0, 2.0), start_heading=math.pi / 2)
    assert square.period_s == pytest.approx(4 * 5.0 / 0.5)
    expected_corners = [(1.0, 2.0), (1.0, 7.0), (-4.0, 7.0), (-4.0, 2.0), (1.0, 2.0)]
    for k, corner in enumerate(expected_corners):
        sample = square.sample(k * 10.0)
        assert (sample.x, sample.y) == pytest.approx(corner, abs=1e-9)
    times = np.linspace(0.0, square.period_s, 4001)
    points = np.array([(square.sample(float(t)).x, square.sample(float(t)).y) for t in times])
    path_length = float(np.sum(np.hypot(*np.diff(points, axis=0).T)))
    assert path_length == pytest.approx(4 * 5.0, rel=1e-3)


@pytest.mark.parametrize("square", [ROUND_SQUARE, STOP_SQUARE], ids=["round", "stop-and-turn"])
def test_admissible_squares_are_continuous_and_close(square: Square) -> None:
    assert square.admissible()
    instants = square_breakpoints(square)
    assert square.period_s == pytest.approx(instants[-1])
    epsilon = 1e-7
    for instant in instants[1:-1]:
        before, after = square.sample(instant - epsilon), square.sample(instant + epsilon)
        assert math.hypot(after.x - before.x, after.y - before.y) < 5 * epsilon
        assert abs(wrap_angle(after.phi - before.phi)) < 5 * epsilon
    start, lap = square.sample(0.0), square.sample(square.period_s)
    assert (lap.x, lap.y) == pytest.approx((start.x, start.y), abs=1e-9)
    assert wrap_angle(lap.phi - start.phi) == pytest.approx(0.0, abs=1e-9)


def test_round_square_geometry() -> None:
    square = Square(side=10.0, speed=1.0, corner="round", corner_radius=2.0)
    first = square.sample(0.0)
    assert (first.x, first.y, first.phi) == pytest.approx((2.0, 0.0, 0.0))
    middle = square.sample(3.0)  # halfway along the first 6 m straight
    assert (middle.x, middle.y) == pytest.approx((5.0, 0.0))
    on_fillet = square.sample(6.0 + math.pi / 2)  # halfway round the first fillet (radius 2 m)
    centre = (8.0, 2.0)
    assert math.hypot(on_fillet.x - centre[0], on_fillet.y - centre[1]) == pytest.approx(2.0)
    assert on_fillet.phi == pytest.approx(math.pi / 4)
    assert on_fillet.omega == pytest.approx(0.5)
    for t in np.linspace(0.0, square.period_s, 500):
        s = square.sample(float(t))
        assert -1e-9 <= s.x <= 10.0 + 1e-9 and -1e-9 <= s.y <= 10.0 + 1e-9


def test_stop_and_turn_turns_in_place_at_the_corner() -> None:
    square = Square(side=4.0, speed=1.0, corner="stop-and-turn", turn_rate=0.5)
    turning = square.sample(4.0 + 1.0)
    assert (turning.x, turning.y) == pytest.approx((4.0, 0.0))
    assert (turning.v, turning.omega) == (0.0, 0.5)
    assert turning.phi == pytest.approx(0.5)
    after_turn = square.sample(4.0 + math.pi + 1.0)
    assert (after_turn.x, after_turn.y, after_turn.phi) == pytest.approx((4.0, 1.0, math.pi / 2))


# ---------------------------------------------------------------------------------------------
# figure eight


@PROPERTY
@given(t=st.floats(min_value=0.0, max_value=1e3))
def test_figure8_speed_never_reaches_zero(t: float) -> None:
    figure = Figure8(size=5.0, period=30.0)
    assert figure.sample(t).v >= figure.min_speed * (1 - 1e-12)


def test_figure8_shape_and_lowest_speed() -> None:
    figure = Figure8(size=5.0, period=30.0, centre=(1.0, 1.0))
    start = figure.sample(0.0)
    assert (start.x, start.y, start.phi) == pytest.approx((1.0, 1.0, math.pi / 4))
    right_tip = figure.sample(7.5)
    assert (right_tip.x, right_tip.y, right_tip.phi) == pytest.approx((6.0, 1.0, -math.pi / 2))
    assert right_tip.omega < 0.0  # right lobe clockwise
    theta = math.acos(math.sqrt(3.0 / 8.0))  # cos^2 = 3/8 minimises the speed
    slowest = figure.sample(theta / (2 * math.pi) * 30.0)
    assert slowest.v == pytest.approx(figure.min_speed, rel=1e-12)
    assert slowest.v_dot == pytest.approx(0.0, abs=1e-12)


# ---------------------------------------------------------------------------------------------
# waypoint spline


def test_spline_passes_through_waypoints(spline: WaypointTrajectory) -> None:
    for t, x, y in zip(spline.times, spline.xs, spline.ys, strict=True):
        sample = spline.sample(t)
        assert (sample.x, sample.y) == pytest.approx((x, y), abs=1e-12)


def test_spline_hand_computed_three_points() -> None:
    # natural spline through (0,0), (1,1), (2,0): M1 = -3, so s(t) = 1.5 t - 0.5 t^3 on [0, 1]
    coeffs = natural_cubic_coefficients(np.array([0.0, 1.0, 2.0]), np.array([[0.0], [1.0], [0.0]]))
    assert coeffs[0, :, 0] == pytest.approx([0.0, 1.5, 0.0, -0.5])
    assert coeffs[1, :, 0] == pytest.approx([1.0, 0.0, -1.5, 0.5])


def test_spline_is_c2_and_natural(spline: WaypointTrajectory) -> None:
    times = np.array(spline.times)
    coeffs = natural_cubic_coefficients(times, np.column_stack([spline.xs, spline.ys]))
    h = np.diff(times)[:, None]
    a, b, c, d = (coeffs[:, k] for k in range(4))
    end_value = a + b * h + c * h**2 + d * h**3
    end_slope = b + 2 * c * h + 3 * d * h**2
    end_curvature = 2 * c + 6 * d * h
    np.testing.assert_allclose(end_value[:-1], a[1:], atol=1e-12)
    np.testing.assert_allclose(end_slope[:-1], b[1:], atol=1e-12)
    np.testing.assert_allclose(end_curvature[:-1], 2 * c[1:], atol=1e-12)
    np.testing.assert_allclose(c[0], 0.0, atol=1e-15)
    np.testing.assert_allclose(end_curvature[-1], 0.0, atol=1e-12)


def test_spline_of_collinear_uniform_points_is_the_line(tmp_path: Path) -> None:
    path = write_csv(tmp_path / "line.csv", "t,x,y\n0,0,0\n2,1.2,1.6\n4,2.4,3.2\n7,4.2,5.6\n")
    line = WaypointTrajectory.from_csv(path)
    for t in (0.0, 0.7, 3.3, 6.9):
        sample = line.sample(t)
        assert sample.v == pytest.approx(1.0)
        assert sample.phi == pytest.approx(math.atan2(0.8, 0.6))
        assert sample.omega == pytest.approx(0.0, abs=1e-12)
    assert line.name == f"file:{path}"


def test_spline_holds_end_poses_at_rest(tmp_path: Path) -> None:
    path = write_csv(tmp_path / "late.csv", "x,t,y\n0,2,0\n1,3,1\n3,4,1\n4,5,3\n")
    trajectory = WaypointTrajectory.from_csv(path)
    assert trajectory.duration_s == 5.0
    early, end, late = trajectory.sample(1.0), trajectory.sample(5.0), trajectory.sample(60.0)
    assert (early.x, early.y, early.v, early.omega) == (0.0, 0.0, 0.0, 0.0)
    assert early.phi == pytest.approx(trajectory.sample(2.0).phi)
    assert (late.x, late.y) == pytest.approx((4.0, 3.0))
    assert (late.v, late.omega, late.v_dot, late.omega_dot) == (0.0, 0.0, 0.0, 0.0)
    assert late.phi == pytest.approx(end.phi)
    assert end.v > 0.0


def test_spline_phi_column_is_checked(tmp_path: Path) -> None:
    forward = "t,x,y,phi\n0,0,0,0\n1,1,0,0\n2,2,0,0\n"
    assert WaypointTrajectory.from_csv(write_csv(tmp_path / "fwd.csv", forward)).sample(1).v > 0
    reverse = "t,x,y,phi\n0,0,0,0\n1,1,0,3.14159\n2,2,0,0\n"
    with pytest.raises(TrajectoryError, match=r":3: column 'phi'"):
        WaypointTrajectory.from_csv(write_csv(tmp_path / "rev.csv", reverse))


@pytest.mark.parametrize(
    ("text", "pattern"),
    [
        ("t,x,y\n0,0,0\n1,1,0\n1,2,0\n", r":4: column 't'.*not after"),
        ("t,x,y\n0,0,0\n2,1,0\n1,2,0\n", r":4: column 't'.*not after"),
        ("t,x,y\n0,0,0\n1,nan,0\n2,2,0\n", r":3: column 'x'.*not finite"),
        ("t,x,y\n0,0,0\n1,1,0\n2,2,abc\n", r":4: column 'y'.*not a number"),
        ("t,x,y\n0,0,0\n1,1,0\n", r"2 waypoint rows, at least 3"),
        ("t,x\n0,0\n1,1\n2,2\n", r":1: header is missing column 'y'"),
        ("t,x,y,z\n0,0,0,0\n", r":1: unknown column 'z'"),
        ("t,x,y\n0,0,0\n1,1\n2,2,0\n", r":3: expected 3 fields"),
        ("# comment\n\nt,x,y\n-1,0,0\n1,1,0\n2,2,0\n", r":4: column 't'.*negative"),
        ("", r"file is empty"),
        ("t,x,y\n0,0,0\n1,1,0\n2,0,0\n", r"spline speed falls to .* between line 2 and line 3"),
    ],
    ids=[
        "repeated-t",
        "decreasing-t",
        "nan",
        "not-a-number",
        "too-few-rows",
        "missing-column",
        "unknown-column",
        "field-count",
        "negative-t",
        "empty",
        "speed-zero",
    ],
)
def test_bad_waypoint_files_name_line_and_column(tmp_path: Path, text: str, pattern: str) -> None:
    path = write_csv(tmp_path / "bad.csv", text)
    with pytest.raises(TrajectoryError, match=pattern) as caught:
        WaypointTrajectory.from_csv(path)
    assert str(path) in str(caught.value)
    assert "\n" not in str(caught.value)


def test_spline_speed_check_finds_the_exact_minimum_inside_a_segment() -> None:
    times, xs, ys = (0.0, 1.0, 3.0), (0.0, 1.0, 0.2), (0.0, 0.05, 0.3)
    coeffs = natural_cubic_coefficients(np.array(times), np.column_stack([xs, ys]))
    slowest, where = math.inf, 0.0
    for segment, (start, end) in enumerate(itertools.pairwise(times)):
        tau = np.linspace(0.0, end - start, 200_001)[:, None]
        _, b, c, d = coeffs[segment]
        speeds = np.hypot(*(b + 2 * c * tau + 3 * d * tau**2).T)
        if speeds.min() < slowest:
            slowest, where = float(speeds.min()), start + float(tau[int(speeds.argmin()), 0])
    assert slowest > 0.01 and min(abs(where - t) for t in times) > 0.05  # inside a segment
    WaypointTrajectory(times=times, xs=xs, ys=ys, min_speed=slowest * 0.999)
    with pytest.raises(TrajectoryError, match=r"spline speed falls to"):
        WaypointTrajectory(times=times, xs=xs, ys=ys, min_speed=slowest * 1.001)


def test_missing_waypoint_file(tmp_path: Path) -> None:
    with pytest.raises(TrajectoryError, match=r"cannot read waypoint file"):
        WaypointTrajectory.from_csv(tmp_path / "absent.csv")


def test_direct_waypoint_construction_names_rows() -> None:
    with pytest.raises(TrajectoryError, match=r"row 2: column 't'"):
        WaypointTrajectory(times=(0.0, 1.0, 0.5), xs=(0.0, 1.0, 2.0), ys=(0.0, 0.0, 0.0))
    with pytest.raises(TrajectoryError, match=r"equal lengths"):
        WaypointTrajectory(times=(0.0, 1.0, 2.0), xs=(0.0, 1.0), ys=(0.0, 0.0, 0.0))


# ---------------------------------------------------------------------------------------------
# parameter validation, sample times, wrap_angle


@pytest.mark.parametrize(
    ("build", "pattern"),
    [
        (lambda: Circle(radius=0.0), r"^Circle\.radius must be > 0 \(m\), got 0\.0$"),
        (lambda: Circle(angular_rate=math.nan), r"^Circle\.angular_rate must be finite"),
        (lambda: Circle(direction=2), r"^Circle\.direction must be \+1"),
        (lambda: Circle(radius=True), r"^Circle\.radius must be a number"),
        (lambda: Circle(centre=(1.0,)), r"^Circle\.centre must be a point"),
        (lambda: Square(speed=-1.0), r"^Square\.speed must be > 0"),
        (lambda: Square(corner="smooth"), r"^Square\.corner must be one of"),
        (lambda: Square(corner="round", side=2.0, corner_radius=1.5), r"corner_radius must be <="),
        (lambda: Square(turn_rate=0.0), r"^Square\.turn_rate must be > 0"),
        (lambda: Figure8(period=-3.0), r"^Figure8\.period must be > 0 \(s\)"),
        (lambda: Figure8(size="big"), r"^Figure8\.size must be a number"),
    ],
)
def test_invalid_parameters_raise_naming_them(build: object, pattern: str) -> None:
    with pytest.raises(TrajectoryParameterError, match=pattern):
        build()  # type: ignore[operator]


@pytest.mark.parametrize("t", [-0.1, math.nan, math.inf])
def test_bad_sample_times_raise(t: float, spline: WaypointTrajectory) -> None:
    for trajectory in (Circle(), Square(), Figure8(), spline):
        with pytest.raises(TrajectoryError, match=r"t must be a finite time >= 0 s"):
            trajectory.sample(t)


@PROPERTY
@given(angle=st.floats(min_value=-1e6, max_value=1e6))
def test_wrap_angle_range_and_equivalence(angle: float) -> None:
    wrapped = wrap_angle(angle)
    assert -math.pi < wrapped <= math.pi
    turns = (angle - wrapped) / (2 * math.pi)
    assert turns == pytest.approx(round(turns), abs=1e-9)


def test_wrap_angle_edges() -> None:
    assert wrap_angle(math.pi) == math.pi
    assert wrap_angle(-math.pi) == math.pi
    assert wrap_angle(3 * math.pi) == pytest.approx(math.pi)
    assert wrap_angle(-0.5) == -0.5
    with pytest.raises(TrajectoryError, match="finite"):
        wrap_angle(math.nan)


# ---------------------------------------------------------------------------------------------
# factory


def trajectory_of(raw: dict[str, object], override: str | None = None, **kwargs: object):
    """A raw ``trajectory`` section parsed as a config's is, then built."""
    return make_trajectory(parse_section(TrajectorySection, raw, "trajectory"), override, **kwargs)


def test_factory_builds_each_kind(tmp_path: Path) -> None:
    write_csv(tmp_path / "lap.csv", smooth_waypoint_rows())
    section = {
        "kind": "circle",
        "circle": {"radius": 5, "angular_rate": 0.2, "centre": [1, 2], "direction": -1},
        "square": {"side": 4.0, "corner": "round", "corner_radius": 1.0, "start": [0, 1]},
        "figure8": {"size": 3.0, "period": 20.0},
        "file": "lap.csv",
        "start_ramp_s": 0.0,
    }
    circle = trajectory_of(section, base_dir=tmp_path)
    assert circle == Circle(radius=5.0, angular_rate=0.2, centre=(1.0, 2.0), direction=-1)
    assert trajectory_of(section, "square", base_dir=tmp_path) == Square(
        side=4.0, corner="round", corner_radius=1.0, start=(0.0, 1.0)
    )
    assert trajectory_of({**section, "kind": "figure8"}) == Figure8(size=3.0, period=20.0)
    from_file = trajectory_of({**section, "kind": "file"}, base_dir=tmp_path)
    assert isinstance(from_file, WaypointTrajectory) and from_file.duration_s == 9.0
    override_file = trajectory_of(section, str(tmp_path / "lap.csv"))
    assert isinstance(override_file, WaypointTrajectory)


def test_schema_defaults_are_the_trajectory_classes_defaults() -> None:
    unramped = {"start_ramp_s": 0.0}
    assert trajectory_of({"kind": "circle", **unramped}) == Circle()
    assert trajectory_of({"kind": "square", **unramped}) == Square()
    assert trajectory_of({"kind": "figure8", **unramped}) == Figure8()
    assert trajectory_of({"kind": "command"}).limits == CommandLimits()


@pytest.mark.parametrize(
    ("section", "override", "pattern"),
    [
        ({"kind": "circle", "circle": {"rad": 5}}, None, r"^trajectory\.circle\.rad: unknown key"),
        (
            {"kind": "square", "square": {"speed": 0}},
            None,
            r"^trajectory\.square\.speed: must be >",
        ),
        ({"kind": "circle", "figure8": {"period": "x"}}, None, r"^trajectory\.figure8\.period"),
        ({"kind": "circle", "circle": {"centre": [0, None]}}, None, r"trajectory\.circle\.centre"),
        ({"kind": "circle", "circle": {"direction": 2}}, None, r"^trajectory\.circle\.direction"),
        ({"kind": "circle", "speed": 1}, None, r"^trajectory\.speed: unknown key"),
        ({"kind": "helix"}, None, r"^trajectory\.kind: must be one of .*'helix'"),
        (
            {"kind": "circle", "square": {"corner": "round", "corner_radius": 6.0}},
            None,
            r"^trajectory\.square\.corner_radius",
        ),
        ({"kind": "file"}, None, r"^trajectory\.file is missing"),
        ({"kind": "file", "file": 3}, None, r"^trajectory\.file: must be a string"),
        ({"kind": "circle", "circle": [1, 2]}, None, r"^trajectory\.circle: must be a mapping"),
        ({"kind": "circle"}, "", r"^--trajectory must be one of"),
        ({"kind": "circle"}, "no/such/file.csv", r"no/such/file\.csv: cannot read"),
    ],
)
def test_factory_errors_name_the_key(
    section: dict[str, object], override: str | None, pattern: str
) -> None:
    with pytest.raises((ConfigError, TrajectoryError), match=pattern) as info:
        trajectory_of(section, override)
    assert "\n" not in str(info.value)


# -- ramped start -----------------------------------------------------------------------------


@pytest.mark.parametrize("t", [0.3, 1.7, 2.9, 4.5])
def test_ramped_start_derivatives_match_finite_differences(t):
    from firmware_py.trajectory import Circle, RampedStart

    ramped = RampedStart(Circle(), 3.0)
    h = 1e-5
    a, b, c = ramped.sample(t - h), ramped.sample(t), ramped.sample(t + h)
    assert b.v_dot == pytest.approx((c.v - a.v) / (2 * h), rel=1e-5, abs=1e-8)
    assert b.omega_dot == pytest.approx((c.omega - a.omega) / (2 * h), rel=1e-5, abs=1e-8)
    speed = math.hypot(c.x - a.x, c.y - a.y) / (2 * h)
    assert speed == pytest.approx(b.v, rel=1e-5, abs=1e-8)


def test_ramped_start_is_at_rest_then_at_full_speed():
    from firmware_py.trajectory import Circle, RampedStart

    circle = Circle()
    ramped = RampedStart(circle, 4.0)
    start = ramped.sample(0.0)
    assert (start.v, start.omega, start.v_dot) == (0.0, 0.0, 0.0)
    assert (start.x, start.y) == pytest.approx((circle.sample(0).x, circle.sample(0).y))
    late = ramped.sample(10.0)
    assert late.v == pytest.approx(circle.sample(8.0).v)
    assert late.x == pytest.approx(circle.sample(8.0).x)  # half the ramp behind


def test_factory_wraps_with_start_ramp_and_rejects_negative():
    from firmware_py.trajectory import RampedStart

    assert isinstance(trajectory_of({"kind": "circle", "start_ramp_s": 2.0}), RampedStart)
    assert not isinstance(trajectory_of({"kind": "circle", "start_ramp_s": 0.0}), RampedStart)
    with pytest.raises(ConfigError, match=r"^trajectory\.start_ramp_s: must be >= 0"):
        trajectory_of({"kind": "circle", "start_ramp_s": -1})


@pytest.mark.parametrize("t", [0.0, 1.25, 2.0, 3.999, 4.0, 4.5, 37.0, 5, 1e6])
def test_the_ramped_circle_is_the_time_warp_of_the_circle_to_the_last_digit(t):
    """Before, at and after the ramp's end, for float and int times: the sample is the circle's
    at progress(t) with v, ω and their derivatives chained through ṡ and s̈."""
    from firmware_py.trajectory import Circle, RampedStart

    circle = Circle(radius=7.0, angular_rate=0.3, direction=-1, start_angle=1.0)
    ramped = RampedStart(circle, 4.0)
    s, rate, accel = ramped.progress(float(t))
    b = circle.sample(s)
    got = ramped.sample(t)
    assert repr(got) == repr(
        type(got)(
            float(t),
            b.x,
            b.y,
            b.phi,
            b.v * rate,
            b.omega * rate,
            b.v_dot * rate * rate + b.v * accel,
            b.omega_dot * rate * rate + b.omega * accel,
        )
    )
    assert -math.pi < got.phi <= math.pi


@pytest.mark.parametrize("t", [math.nan, -1e-9, math.inf, True, "1.0"])
def test_the_circle_and_the_ramp_refuse_a_bad_time_in_one_line(t):
    from firmware_py.trajectory import Circle, RampedStart

    for trajectory, owner in ((Circle(), "Circle"), (RampedStart(Circle(), 2.0), "RampedStart")):
        with pytest.raises(TrajectoryError, match=rf"^{owner}\.sample: t must be a finite time"):
            trajectory.sample(t)
