"""Tests of tools/vcan_run.py: real SocketCAN (vcan) via the host kernel or user-mode Linux.

Tests that boot a guest skip when the runner cannot work on this machine (no network and no
cache, unsupported architecture, host tools missing without root) unless SSMP_REQUIRE_VCAN=1,
which turns that skip into a failure.
"""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

# Not `vcan`: these tests need no SocketCAN on the host (the runner makes its own in a guest);
# the ones that boot a guest are `slow`.

REPO = Path(__file__).resolve().parents[1]
RUNNER_PATH = REPO / "tools" / "vcan_run.py"
WRAPPER = REPO / "tools" / "vcan-run"


def _load_runner():
    spec = importlib.util.spec_from_file_location("vcan_run", RUNNER_PATH)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["vcan_run"] = module
    spec.loader.exec_module(module)
    return module


vr = _load_runner()

CAN_PAIR_SCRIPT = textwrap.dedent(
    """
    import can
    with can.Bus(interface="socketcan", channel="vcan0") as tx, \\
            can.Bus(interface="socketcan", channel="vcan0") as rx:
        tx.send(can.Message(arbitration_id=0x123, data=b"\\x01\\x02\\xfe", is_extended_id=False))
        frame = rx.recv(5.0)
        assert frame is not None, "no frame received on vcan0"
        print(hex(frame.arbitration_id), frame.data.hex(), frame.channel)
    """
)


@pytest.fixture(scope="session")
def runner_ready() -> None:
    """Skip (or fail under SSMP_REQUIRE_VCAN=1) when the runner cannot work here."""
    try:
        if vr.resolve_mode("auto") == "uml":
            vr.ensure_host_tools({"modprobe": "kmod", "ip": "iproute2"}, log=lambda _m: None)
            vr.ensure_bundle(log=lambda _m: None)
    except (vr.NetworkError, vr.UnsupportedHostError, vr.HostToolMissingError) as exc:
        if os.environ.get("SSMP_REQUIRE_VCAN") == "1":
            pytest.fail(f"SSMP_REQUIRE_VCAN=1 but the vcan runner cannot work here: {exc}")
        pytest.skip(f"vcan runner unavailable: {exc}")


@pytest.fixture(scope="session")
def uml_bundle(runner_ready: None):
    """The installed UML bundle (for tests specific to the user-mode-Linux path)."""
    if os.environ.get("SSMP_VCAN_GUEST") == "1":
        pytest.skip("inside a vcan-run guest: UML does not nest (vcan is native here)")
    try:
        return vr.ensure_bundle(log=lambda _m: None)
    except (vr.NetworkError, vr.UnsupportedHostError, vr.HostToolMissingError) as exc:
        if os.environ.get("SSMP_REQUIRE_VCAN") == "1":
            pytest.fail(f"SSMP_REQUIRE_VCAN=1 but the UML bundle is unavailable: {exc}")
        pytest.skip(f"UML bundle unavailable: {exc}")


# ------------------------------------------------------------------ behaviour of a run


@pytest.mark.slow
def test_exit_code_stdout_and_stderr_come_back_exactly(runner_ready: None) -> None:
    script = r'printf "a\nb"; printf "err\r\n\000\377" >&2; exit 7'
    result = vr.run_in_vcan(["sh", "-c", script], timeout=60)
    assert result.returncode == 7
    assert result.stdout == b"a\nb"
    assert result.stderr == b"err\r\n\x00\xff"
    assert result.timed_out is False


@pytest.mark.slow
def test_cwd_and_environment_reach_the_command(runner_ready: None, tmp_path: Path) -> None:
    env = {"PATH": os.environ["PATH"], "SSMP_TEST_VALUE": "a b'c\n$HOME"}
    result = vr.run_in_vcan(
        ["sh", "-c", 'pwd; printf "%s|" "$SSMP_TEST_VALUE" "${HOME-unset}"'],
        timeout=60,
        cwd=tmp_path,
        env=env,
        text=True,
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout == f"{tmp_path}\na b'c\n$HOME|unset|"


@pytest.mark.slow
def test_vcan_links_are_up_inside(runner_ready: None) -> None:
    result = vr.run_in_vcan(
        ["sh", "-c", "ip -o link show vcan0 && ip -o link show vcan1"], timeout=60, text=True
    )
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert len(lines) == 2
    for name, line in zip(("vcan0", "vcan1"), lines, strict=True):
        assert f": {name}:" in line
        assert ",UP," in line or "<UP," in line or ",UP>" in line


@pytest.mark.slow
def test_python_can_frame_round_trip_between_two_sockets(runner_ready: None) -> None:
    result = vr.run_in_vcan([sys.executable, "-c", CAN_PAIR_SCRIPT], timeout=60, cwd=REPO)
    assert result.returncode == 0, result.stderr.decode(errors="replace")
    assert result.stdout == b"0x123 0102fe vcan0\n"


@pytest.mark.slow
def test_hung_command_is_killed_at_the_timeout(runner_ready: None) -> None:
    started = time.monotonic()
    proc = subprocess.run(
        [str(WRAPPER), "--timeout", "2", "--", "sleep", "60"],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    elapsed = time.monotonic() - started
    assert proc.returncode == vr.EXIT_TIMEOUT
    assert "timed out after 2 s" in proc.stderr
    assert 1.9 <= elapsed < 10.0


# ------------------------------------------------------------------ the UML path


@pytest.mark.slow
def test_second_run_reuses_the_cache_and_starts_fast(uml_bundle) -> None:
    manifest = uml_bundle.root / "manifest.json"
    before = manifest.stat().st_mtime_ns
    started = time.monotonic()
    proc = subprocess.run(
        [str(WRAPPER), "--mode", "uml", "--", "true"],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    elapsed = time.monotonic() - started
    assert proc.returncode == 0, proc.stderr
    assert "installing" not in proc.stderr and "downloading" not in proc.stderr
    assert manifest.stat().st_mtime_ns == before
    assert not (uml_bundle.root.parent / "apt-state").exists()
    # Measured ~0.45 s (wrapper start + hash check + boot + halt); 2 s is the target.
    assert elapsed <= 2.0 * 1.5, f"cached start took {elapsed:.2f} s"


@pytest.mark.slow
def test_failed_guest_setup_raises_boot_failed_with_log_tail(uml_bundle) -> None:
    # "lo" already exists in the guest, so creating it as a vcan link fails during setup.
    with pytest.raises(vr.BootFailedError) as info:
        vr.run_in_vcan(["true"], timeout=60, mode="uml", links=("vcan0", "lo"))
    message = str(info.value)
    assert "\n" not in message
    assert "setup failed" in message and "File exists" in message


@pytest.mark.slow
def test_bundle_corruption_is_detected_by_hash(uml_bundle, tmp_path: Path) -> None:
    copy = tmp_path / "bundle"
    shutil.copytree(uml_bundle.root, copy, symlinks=True)
    assert vr.bundle_file_problem(copy) is None
    # The copy is complete but patched for the original path, so it is not usable as is.
    assert "built for" in (vr.bundle_problem(copy, vr.current_pins()) or "")
    libc = copy / "lib" / "libc.so.6"
    original = libc.read_bytes()
    corrupted = bytearray(original)
    corrupted[4096] ^= 0xFF
    libc.write_bytes(bytes(corrupted))
    assert vr.bundle_file_problem(copy) == "lib/libc.so.6 fails its SHA-256 check"
    libc.write_bytes(original)
    (copy / "linux.uml").unlink()
    assert vr.bundle_file_problem(copy) == "linux.uml is missing"


@pytest.mark.slow
def test_cache_manifest_records_pins_and_can_modules(uml_bundle) -> None:
    manifest = json.loads((uml_bundle.root / "manifest.json").read_text())
    assert manifest["packages"] == {"user-mode-linux": "7.2um1", "libc6": "2.41-12+deb13u5"}
    assert manifest["deb_sha256"]["user-mode-linux"] == vr.UML_PIN.sha256
    assert manifest["deb_sha256"]["libc6"] == vr.LIBC_PIN.sha256
    names = {vr._module_name(path) for path in manifest["modules"]}
    assert {"can", "can-raw", "can-bcm", "can-gw", "vcan", "vxcan", "can-dev"} <= names
    size = sum(p.stat().st_size for p in uml_bundle.root.rglob("*") if p.is_file())
    assert size < 25 * 1024 * 1024


def test_unreachable_mirror_gives_one_line_network_error(
    runner_ready: None, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    if shutil.which("apt-get") is None or vr.find_tool("patchelf") is None:
        pytest.skip("needs apt-get and patchelf on the host")
    monkeypatch.setenv("SSMP_VCAN_MIRROR", "http://127.0.0.1:9/debian")
    with pytest.raises(vr.NetworkError) as info:
        vr.ensure_bundle(tmp_path / "cache", log=lambda _m: None)
    message = str(info.value)
    assert "\n" not in message
    assert "http://127.0.0.1:9/debian" in message and "Connection refused" in message
    assert sorted(p.name for p in (tmp_path / "cache").iterdir()) == [".lock"]


# ------------------------------------------------------------------ host detection, no guest


FAKE_IP = """#!/bin/sh
state="$FAKE_IP_STATE"
echo "$*" >> "$state/calls"
case "$*" in
  "-o link show dev "*)
    name=${*##* }
    [ -e "$state/$name" ] || exit 1
    printf '9: %s: <NOARP%s> mtu 72\\n' "$name" "$(cat "$state/$name")"
    exit 0 ;;
  "link add "*" type vcan") set -- $*; : > "$state/$3"; exit 0 ;;
  "link set "*" up") set -- $*; printf ',UP,LOWER_UP' > "$state/$3"; exit 0 ;;
esac
exit 2
"""


def test_host_with_vcan_runs_the_command_directly(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    (bin_dir / "ip").write_text(FAKE_IP)
    (bin_dir / "ip").chmod(0o755)
    state = tmp_path / "state"
    state.mkdir()
    (state / "vcan0").write_text("")  # vcan0 exists but is down; vcan1 is missing
    monkeypatch.setenv("FAKE_IP_STATE", str(state))
    monkeypatch.setenv("PATH", f"{bin_dir}{os.pathsep}{os.environ['PATH']}")
    monkeypatch.delenv("SSMP_VCAN_MODE", raising=False)
    result = vr.run_in_vcan(
        ["sh", "-c", 'printf "x\\ny"; echo e >&2; exit 3'], timeout=30, cwd=tmp_path
    )
    assert result.mode == "native"
    assert (result.returncode, result.stdout, result.stderr) == (3, b"x\ny", b"e\n")
    calls = (state / "calls").read_text().splitlines()
    assert "link set vcan0 up" in calls
    assert calls.index("link add vcan1 type vcan") < calls.index("link set vcan1 up")


def test_native_timeout_kills_the_command(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("SSMP_VCAN_MODE", raising=False)
    monkeypatch.setattr(vr, "host_has_vcan", lambda _link="vcan0": True)
    monkeypatch.setattr(vr, "bring_up_host_links", lambda _links: None)
    started = time.monotonic()
    result = vr.run_in_vcan(["sleep", "30"], timeout=0.5)
    assert result.returncode == vr.EXIT_TIMEOUT and result.timed_out
    assert "timed out after 0.5 s" in result.message
    assert time.monotonic() - started < 5.0


def test_wrong_architecture_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(vr.platform, "machine", lambda: "aarch64")
    with pytest.raises(vr.UnsupportedHostError, match="'aarch64' is not supported"):
        vr.ensure_bundle(Path("/nonexistent-cache"))


def test_missing_tool_without_root_names_the_install_command(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(vr, "_is_root", lambda: False)
    with pytest.raises(vr.HostToolMissingError) as info:
        vr.ensure_host_tools({"ssmp-no-such-tool": "ssmp-no-such-pkg"}, log=lambda _m: None)
    assert "sudo apt-get install -y --no-install-recommends ssmp-no-such-pkg" in str(info.value)


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"cmd": [], "timeout": 1.0}, "non-empty list"),
        ({"cmd": ["true"], "timeout": 0.0}, "timeout must be a positive"),
        ({"cmd": ["true"], "timeout": float("nan")}, "timeout must be a positive"),
        ({"cmd": ["true"], "timeout": 1.0, "mem": "lots"}, "mem must look like 512M"),
        ({"cmd": ["true"], "timeout": 1.0, "mode": "qemu"}, "mode must be one of"),
        ({"cmd": ["true"], "timeout": 1.0, "links": ("a b",)}, "link name"),
        ({"cmd": ["true"], "timeout": 1.0, "vcan_options": ("echo",)}, "name=value"),
    ],
)
def test_bad_arguments_are_rejected_with_a_named_value(kwargs: dict, fragment: str) -> None:
    cmd = kwargs.pop("cmd")
    with pytest.raises(ValueError, match=fragment):
        vr.run_in_vcan(cmd, **kwargs)


def test_cli_without_command_is_a_usage_error() -> None:
    proc = subprocess.run(
        [sys.executable, str(RUNNER_PATH), "--timeout", "3"],
        capture_output=True,
        text=True,
        timeout=30,
        check=False,
    )
    assert proc.returncode == 2
    assert "no command given" in proc.stderr


# ------------------------------------------------------------------ pure helpers


def test_mirror_is_taken_from_the_hosts_debian_sources(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("SSMP_VCAN_MIRROR", raising=False)
    deb822 = tmp_path / "debian.sources"
    deb822.write_text(
        "Types: deb\nURIs: http://mirror.example/debian-security\nSuites: bookworm-security\n"
        "Components: main\n\n"
        "Types: deb\n# a comment\nURIs: http://mirror.example/debian\n"
        "Suites: bookworm bookworm-updates\nComponents: main\n"
    )
    one_line = tmp_path / "other.list"
    one_line.write_text(
        "# deb http://commented.example/debian bookworm main\n"
        "deb [signed-by=/k.gpg arch=amd64] http://proxy.example:3142/debian/ trixie main\n"
    )
    ubuntu = tmp_path / "ubuntu.list"
    ubuntu.write_text("deb http://archive.ubuntu.com/ubuntu jammy main\n")
    assert vr.discover_debian_mirror([deb822]) == "http://mirror.example/debian"
    assert vr.discover_debian_mirror([ubuntu, one_line]) == "http://proxy.example:3142/debian"
    assert vr.discover_debian_mirror([ubuntu]) == vr.FALLBACK_MIRROR
    monkeypatch.setenv("SSMP_VCAN_MIRROR", "http://override.example/debian/")
    assert vr.discover_debian_mirror([deb822]) == "http://override.example/debian"


@pytest.mark.parametrize(
    ("output", "error_type", "fragment"),
    [
        (
            "Err:1 http://m/debian forky InRelease\n  Temporary failure resolving 'm'\n",
            "NetworkError",
            "Temporary failure resolving",
        ),
        (
            "E: Version '7.2um1' for 'user-mode-linux' was not found\n",
            "PackageNotFoundError",
            "was not found",
        ),
        ("W: GPG error: http://m forky InRelease: NO_PUBKEY 123\n", "AptError", "signature"),
        ("E: You don't have enough free space in /c.\n", "AptError", "free space"),
    ],
)
def test_apt_failures_are_classified(output: str, error_type: str, fragment: str) -> None:
    error = vr.classify_apt_failure(output, "apt-get update", "http://m/debian")
    assert type(error).__name__ == error_type
    assert fragment in str(error) and "\n" not in str(error)


def test_module_selection_follows_dependencies() -> None:
    modules_dep = (
        "kernel/drivers/net/can/dev/can-dev.ko:\n"
        "kernel/drivers/net/can/vcan.ko: kernel/drivers/net/can/dev/can-dev.ko\n"
        "kernel/drivers/net/can/vxcan.ko: kernel/drivers/net/can/dev/can-dev.ko\n"
        "kernel/net/can/can.ko:\n"
        "kernel/net/can/can-raw.ko: kernel/net/can/can.ko\n"
        "kernel/net/can/can-bcm.ko: kernel/net/can/can.ko\n"
        "kernel/net/can/can-gw.ko: kernel/net/can/can.ko\n"
        "kernel/net/sched/sch_netem.ko:\n"
        "kernel/net/x25/x25.ko:\n"
    )
    selected = vr.select_modules(modules_dep)
    assert "kernel/drivers/net/can/dev/can-dev.ko" in selected
    assert "kernel/net/sched/sch_netem.ko" in selected
    assert "kernel/net/x25/x25.ko" not in selected
    assert len(selected) == 8
    with pytest.raises(vr.BootFailedError, match="no module 'vcan'"):
        vr.select_modules(modules_dep.replace("vcan.ko", "vcanx.ko"))


def test_guest_command_line_follows_the_measured_recipe(tmp_path: Path) -> None:
    argv = vr.uml_command_line(tmp_path / "linux.uml", tmp_path, "256M", 5, 6)
    assert argv[0] == str(tmp_path / "linux.uml")
    for arg in (
        "mem=256M",
        "seccomp=on",
        "rootfstype=hostfs",
        "rootflags=/",
        "con0=null,fd:1",
        "con1=null,fd:2",
        "con2=null,fd:5",
        "con3=null,fd:6",
        f"uml_dir={tmp_path}",
        f"init={tmp_path}/init",
    ):
        assert arg in argv
