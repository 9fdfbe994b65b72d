"""Every bad input stops with one line naming the culprit, the right exit code, no traceback,
and (for output paths and bus specs) before the run has spent its time.

Each case runs the installed ``ssmp`` console script in a fresh process, as a user would.
Exit codes: 2 for bad input (config, CLI argument, file contents), 1 for a runtime failure
(a bus that cannot be opened on this host).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest

SSMP = str(Path(sys.executable).with_name("ssmp"))
#: Everything that fails before the run starts must do so in well under the run's own time:
#: the default run is 100 simulated seconds, ~20 s of CPU here. Interpreter start-up and imports
#: take ~1 s on a loaded 2-vCPU machine.
BEFORE_THE_RUN_S = 6.0


@dataclass(frozen=True)
class Case:
    """``argv`` after ``ssmp``; ``culprit``: text the error line must contain; ``exit_code``."""

    argv: tuple[str, ...]
    culprit: str
    exit_code: int = 2
    setup: Callable[[Path], None] | None = None


def _write(name: str, text: str | bytes) -> Callable[[Path], None]:
    def make(directory: Path) -> None:
        target = directory / name
        if isinstance(text, bytes):
            target.write_bytes(text)
        else:
            target.write_text(text, encoding="utf-8")

    return make


CIRCLE_CSV = "t,x,y\n0,0,0\n5,1,0\n10,2,1\n15,3,3\n"

CASES: dict[str, Case] = {
    # control rate: Sync.CyclePeriod is 100..65535 µs; the encoder staleness window must exceed
    # the period; the plant's integration step must fit in it.
    "rate below the CyclePeriod range": Case(("sim", "--rate", "10"), "--rate"),
    "rate whose period exceeds the stale window": Case(("sim", "--rate", "40"), "--rate"),
    "rate above the plant step": Case(("sim", "--rate", "2000", "--plant", "ideal"), "--rate"),
    "constraint set 23": Case(("sim", "--constraint-set", "23"), "--constraint-set"),
    "duration beyond any sensible run": Case(("sim", "--duration", "1e12"), "--duration"),
    "trajectory neither kind nor file": Case(("sim", "--trajectory", "nosuch"), "--trajectory"),
    "CSV trajectory with a huge value": Case(
        ("sim", "--trajectory", "{dir}/huge.csv"),
        "huge.csv:3",
        setup=_write("huge.csv", "t,x,y\n0,0,0\n5,1e300,0\n10,2,1\n"),
    ),
    "CSV trajectory with a non-number": Case(
        ("sim", "--trajectory", "{dir}/text.csv"),
        "text.csv:4",
        setup=_write("text.csv", "t,x,y\n0,0,0\n5,1,0\n10,two,1\n"),
    ),
    "config that is not UTF-8": Case(
        ("check-config", "{dir}/latin1.yaml"),
        "latin1.yaml",
        setup=_write(
            "latin1.yaml",
            "# heading in \xb0 (degrees)\ncontroller:\n  rate_hz: 500\n".encode("latin-1"),
        ),
    ),
    "exponent rate read as a string by YAML": Case(
        ("check-config", "{dir}/rate.yaml"),
        "controller.rate_hz",
        setup=_write("rate.yaml", "controller:\n  rate_hz: 1e9\n"),
    ),
    "drive command timeout beyond the DBC's CommandTimeout": Case(
        ("check-config", "{dir}/timeout.yaml"),
        "drivers.command_timeout_s",
        setup=_write("timeout.yaml", "drivers:\n  command_timeout_s: 0.3\n"),
    ),
    "unknown bus interface": Case(("sim", "--bus", "nosuch:x"), "nosuch"),
    "report in an unwritable place": Case(("sim", "--report", "/proc/x.json"), "--report"),
    "report is a directory": Case(("sim", "--report", "{dir}"), "--report"),
    "plot in an unwritable place": Case(("sim", "--plot", "/proc/x.png"), "--plot"),
    "can-log in an unwritable place": Case(("sim", "--can-log", "/proc/x.asc"), "--can-log"),
    "can-log with the direct link": Case(
        ("sim", "--link", "direct", "--can-log", "{dir}/x.asc"), "--can-log"
    ),
    "rate whose period equals the stale window": Case(("sim", "--rate", "50"), "--rate 50"),
    "rate written with an exponent keeps its spelling": Case(
        ("sim", "--rate", "1e1"), "--rate 1e1"
    ),
    "config that is not UTF-8 names the line": Case(
        ("check-config", "{dir}/latin1.yaml"),
        "latin1.yaml:2",
        setup=_write("latin1.yaml", "controller:\n  # \xb0\n  rate_hz: 500\n".encode("latin-1")),
    ),
    "evaluate out folder in an unwritable place": Case(
        ("evaluate", "--out", "/proc/x", "--quick"), "--out"
    ),
    "reproduce-paper out folder in an unwritable place": Case(
        ("reproduce-paper", "--out", "/proc/x"), "--out"
    ),
    "bench out folder in an unwritable place": Case(("bench", "--out", "/proc/x"), "--out"),
    "telemetry path in an unwritable place": Case(
        ("sim", "--config", "{dir}/telemetry.yaml"),
        "runtime.telemetry.path",
        setup=_write(
            "telemetry.yaml",
            "extends: "
            + str(Path(__file__).resolve().parents[1] / "config" / "default.yaml")
            + "\nruntime:\n  telemetry:\n    path: /proc/t.msgpack\n",
        ),
    ),
    "evaluate surface that does not exist": Case(
        ("evaluate", "--out", "{dir}/ev", "--surfaces", "lava"), "lava"
    ),
}


def _socketcan_available() -> bool:
    return Path("/sys/class/net/vcan0").exists()


if not _socketcan_available():
    CASES["socketcan on a host without it (sim)"] = Case(
        ("sim", "--bus", "socketcan:vcan0", "--duration", "1"), "socketcan", exit_code=1
    )
    CASES["socketcan on a host without it (plant)"] = Case(
        ("plant", "--bus", "socketcan:vcan0"), "socketcan", exit_code=1
    )


def run_ssmp(argv: list[str], env: dict[str, str] | None = None, timeout: float = 60.0):
    started = time.monotonic()
    proc = subprocess.run(
        [SSMP, *argv],
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**os.environ, **(env or {})},
        stdin=subprocess.DEVNULL,
    )
    return proc, time.monotonic() - started


@pytest.mark.parametrize("name", sorted(CASES))
def test_bad_input_is_one_line_naming_the_culprit(name: str, tmp_path: Path) -> None:
    case = CASES[name]
    if case.setup is not None:
        case.setup(tmp_path)
    argv = [a.replace("{dir}", str(tmp_path)) for a in case.argv]
    proc, elapsed = run_ssmp(argv)
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert proc.returncode == case.exit_code, (proc.returncode, proc.stderr)
    assert "Traceback" not in proc.stderr, proc.stderr
    assert len(lines) == 1, proc.stderr
    assert case.culprit in lines[0], lines[0]
    assert elapsed < BEFORE_THE_RUN_S, f"took {elapsed:.1f} s: the error came after work began"


def test_culprits_on_the_command_line_are_not_blamed_on_the_config_file() -> None:
    proc, _ = run_ssmp(["sim", "--constraint-set", "23"])
    assert "default.yaml" not in proc.stderr, proc.stderr


def test_debug_shows_the_traceback(tmp_path: Path) -> None:
    proc, _ = run_ssmp(["--debug", "sim", "--report", "/proc/x.json"])
    assert proc.returncode == 2
    assert "Traceback" in proc.stderr


def _without_matplotlib(directory: Path) -> dict[str, str]:
    """An environment in which ``import matplotlib`` fails, as in a venv without the extra."""
    shadow = directory / "shadow"
    (shadow / "matplotlib").mkdir(parents=True)
    (shadow / "matplotlib" / "__init__.py").write_text(
        "raise ModuleNotFoundError(\"No module named 'matplotlib'\", name='matplotlib')\n"
    )
    path = os.environ.get("PYTHONPATH", "")
    return {"PYTHONPATH": f"{shadow}{os.pathsep}{path}" if path else str(shadow)}


def test_plot_without_matplotlib_is_refused_before_the_run(tmp_path: Path) -> None:
    proc, elapsed = run_ssmp(
        ["sim", "--plot", str(tmp_path / "p.png")], env=_without_matplotlib(tmp_path)
    )
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert proc.returncode == 2, proc.stderr
    assert len(lines) == 1 and "matplotlib" in lines[0], proc.stderr
    assert elapsed < BEFORE_THE_RUN_S
