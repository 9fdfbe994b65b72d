"""A newcomer's first hour: "wrote" lines, a progress bar on a terminal only, signals that keep
the partial result, provenance in the report, a CSV trajectory's length as the run's, stable
log channels, ``--surfaces`` preset names, and ``evaluate`` without matplotlib."""

from __future__ import annotations

import json
import os
import pty
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ssmp_tools.cli import _load, build_parser
from ssmp_tools.evaluate.cli import surface_levels
from ssmp_tools.evaluate.spec import EvaluationError
from ssmp_tools.preflight import UsageError, blame_cli, writable_output
from tests.test_bad_inputs import SSMP, _without_matplotlib, run_ssmp

CIRCLE_CSV = "t,x,y\n0,0,0\n5,1,0\n10,2,1\n15,3,3\n"


def test_sim_says_where_each_file_went(tmp_path: Path) -> None:
    proc = subprocess.run(
        [SSMP, "sim", "--duration", "1", "--report", "out/report.json", "--plot", "out/sim.png"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert "wrote out/report.json" in lines and "wrote out/sim.png" in lines
    assert proc.stderr == ""  # no bar on a pipe
    report = json.loads((tmp_path / "out" / "report.json").read_text(encoding="utf-8"))
    provenance = report["provenance"]
    assert provenance["config_path"].endswith("default.yaml")
    assert len(provenance["config_sha256"]) == 64
    assert provenance["seed"] == 0 and provenance["initial_offset"] == [0.0, 0.5, 0.2]
    assert provenance["trajectory"]["kind"] == "circle"
    assert provenance["options"] == {"--duration": "1"}
    assert provenance["ssmp_version"] and provenance["time_base"].startswith("s from the start")
    assert "partial" not in report


def _run_on_pty(argv: list[str], cwd: Path, until: bytes, signum: int | None = None):
    """Run ``ssmp argv`` with stderr on a pseudo-terminal (stdout a pipe); once ``until`` is
    on the terminal send ``signum`` (if any); return (exit code, terminal text, stdout)."""
    leader, follower = pty.openpty()
    proc = subprocess.Popen(
        [SSMP, *argv], cwd=cwd, stdout=subprocess.PIPE, stderr=follower, stdin=subprocess.DEVNULL
    )
    os.close(follower)
    seen = b""
    sent = False
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        ready, _, _ = select.select([leader], [], [], 0.2)
        if ready:
            try:
                chunk = os.read(leader, 4096)
            except OSError:  # the child closed the terminal
                break
            if not chunk:
                break
            seen += chunk
        if signum is not None and not sent and until in seen:
            proc.send_signal(signum)
            sent = True
        if proc.poll() is not None and not ready:
            break
    out = proc.communicate(timeout=60)[0].decode()
    os.close(leader)
    return proc.returncode, seen.decode(errors="replace"), out


def test_progress_bar_on_a_terminal(tmp_path: Path) -> None:
    code, terminal, _ = _run_on_pty(["sim", "--duration", "2"], tmp_path, b"100%")
    assert code == 0, terminal
    assert "ssmp sim" in terminal and "100%" in terminal and "|" in terminal


@pytest.mark.slow
@pytest.mark.parametrize(("signum", "code"), [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_a_signal_keeps_the_partial_report_and_figure(
    tmp_path: Path, signum: int, code: int
) -> None:
    argv = ["sim", "--duration", "100", "--report", "r.json", "--plot", "p.png"]
    status, terminal, out = _run_on_pty(argv, tmp_path, b"ssmp sim", signum)
    name = signal.Signals(signum).name
    assert status == code, terminal
    assert f"stopped by {name}" in terminal and "partial" in terminal, terminal
    assert "Traceback" not in terminal
    report = json.loads((tmp_path / "r.json").read_text(encoding="utf-8"))
    assert report["partial"] is True and report["stopped_by"] == name
    assert 0.0 < report["duration_s"] < 100.0
    assert (tmp_path / "p.png").stat().st_size > 0
    assert "wrote r.json" in out


def _args(*argv: str):
    args = build_parser().parse_args(["sim", *argv])
    args.typed = {}
    return args


def test_a_csv_trajectory_sets_the_duration_unless_given(tmp_path: Path) -> None:
    path = tmp_path / "path.csv"
    path.write_text(CIRCLE_CSV, encoding="utf-8")
    cfg = _load(_args("--trajectory", str(path)))
    ramp = cfg["trajectory"]["start_ramp_s"]
    assert cfg["sim"]["duration_s"] == pytest.approx(15.0 + 0.5 * ramp)
    assert _load(_args("--trajectory", str(path), "--duration", "3"))["sim"]["duration_s"] == 3.0
    assert _load(_args())["sim"]["duration_s"] == 100.0


def test_cli_errors_blame_the_option_and_file_errors_the_file(tmp_path: Path) -> None:
    with pytest.raises(UsageError, match=r"^ssmp: --rate 40: controller\.rate_hz"):
        _load(_args("--rate", "40"))
    config = tmp_path / "slow.yaml"
    config.write_text("controller:\n  rate_hz: 40\n", encoding="utf-8")
    args = _args()
    args.config = config
    from firmware_py.config import ConfigError

    with pytest.raises(ConfigError, match=rf"^{config}: controller\.rate_hz: .*stale_after_s"):
        _load(args)
    untouched = ConfigError("f.yaml: sim.seed: bad")
    assert blame_cli(untouched, "f.yaml", {"controller": {"rate_hz": 5.0}}, {}) is untouched


def test_a_failed_output_check_leaves_nothing_behind(tmp_path: Path) -> None:
    target = tmp_path / "new" / "report.json"
    writable_output(target, "--report")
    assert target.parent.is_dir() and not target.exists()


def test_can_log_lines_carry_a_stable_channel(tmp_path: Path) -> None:
    logs = []
    for run in range(2):
        log = tmp_path / f"frames{run}.log"
        proc, _ = run_ssmp(["sim", "--duration", "0.1", "--can-log", str(log)])
        assert proc.returncode == 0, proc.stderr
        logs.append({line.split()[1] for line in log.read_text().splitlines() if line})
    assert logs[0] == logs[1] == {"can0"}


def test_surfaces_accept_preset_names() -> None:
    assert surface_levels(["asphalt", "grass", "ice"]) == ["high", "medium", "low"]
    assert surface_levels(["high", "asphalt"]) == ["high"]
    with pytest.raises(EvaluationError, match="'lava' is not a surface"):
        surface_levels(["lava"])


@pytest.mark.slow
def test_evaluate_quick_without_matplotlib_writes_the_tables(tmp_path: Path) -> None:
    out = tmp_path / "ev"
    proc, _ = run_ssmp(
        ["evaluate", "--quick", "--out", str(out), "--link", "direct", "--sets", "1234"],
        env=_without_matplotlib(tmp_path),
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    assert (out / "evaluation.md").stat().st_size > 0
    assert json.loads((out / "evaluation.json").read_text(encoding="utf-8"))["runs"]
    assert not (out / "rms_position_error.png").exists()
    assert "matplotlib is not installed" in proc.stderr
    assert f"wrote {out / 'evaluation.md'}" in proc.stdout


def test_evaluate_run_plots_without_matplotlib_is_refused_before_the_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from ssmp_tools.evaluate import cli as evaluate_cli

    def no_study(*args: object, **kwargs: object) -> None:
        pytest.fail("the study started although --run-plots cannot be honoured")

    monkeypatch.setattr(evaluate_cli, "matplotlib_available", lambda: False)
    monkeypatch.setattr(evaluate_cli, "evaluate", no_study)
    status = evaluate_cli.main(["--quick", "--out", str(tmp_path / "ev"), "--run-plots"])
    err = capsys.readouterr().err
    assert status == 2 and "--run-plots" in err and "matplotlib" in err


def test_every_help_option_has_a_description() -> None:
    parser = build_parser()
    from ssmp_tools.evaluate.cli import build_parser as evaluate_parser

    parsers = [parser, evaluate_parser()]
    for action in parser._subparsers._group_actions:  # type: ignore[union-attr]
        parsers += [p for p in action.choices.values() if p.add_help]
    for p in parsers:
        for action in p._actions:
            assert action.help, f"{p.prog} {'/'.join(action.option_strings) or action.dest}"


if sys.platform != "linux":  # pty and /proc semantics
    pytestmark = pytest.mark.skip("Linux only")
