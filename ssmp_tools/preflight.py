"""Checks the CLI runs before any work: output paths, optional extras, bus specs, and the
translation of a config error into the command-line option the user typed.

Every failure is a :class:`UsageError` (bad input, exit 2) or a :class:`HostError` (this host
cannot do it, exit 1) whose message is one line naming the culprit.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from firmware_py.config import ConfigError


class UsageError(Exception):
    """Bad command-line input (exit 2)."""


class HostError(Exception):
    """This host cannot do what was asked, e.g. no SocketCAN (exit 1)."""


#: The config key each command-line option overrides.
OPTION_OF_KEY: dict[str, str] = {
    "controller.constraint_set": "--constraint-set",
    "controller.rate_hz": "--rate",
    "controller.slip_compensation": "--slip-compensation",
    "sim.plant": "--plant",
    "sim.duration_s": "--duration",
    "sim.link": "--link",
    "trajectory.kind": "--trajectory",
    "trajectory.file": "--trajectory",
}


def writable_output(path: Path | None, option: str) -> None:
    """Refuse ``path`` unless a file can be created there (parent folders are created now);
    nothing is left behind when the file did not exist."""
    if path is None:
        return
    where = f"ssmp: {option} {path}"
    if path.is_dir():
        raise UsageError(f"{where}: is a directory; give a file name")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"{where}: cannot create its folder: {exc.strerror}") from None
    existed = path.exists()
    try:
        with path.open("a", encoding="utf-8"):
            pass
    except OSError as exc:
        raise UsageError(f"{where}: cannot write: {exc.strerror}") from None
    if not existed:
        path.unlink()


def writable_directory(path: Path | None, option: str) -> None:
    """Refuse ``path`` unless it is (or can be made) a folder files can be written in."""
    if path is None:
        return
    where = f"ssmp: {option} {path}"
    if path.exists() and not path.is_dir():
        raise UsageError(f"{where}: is a file, not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"{where}: cannot create the folder: {exc.strerror}") from None
    writable_output(path / ".ssmp-write-check", option)


def matplotlib_available() -> bool:
    """True when ``import matplotlib`` works (the ``plot`` extra is installed)."""
    try:
        return importlib.util.find_spec("matplotlib") is not None and _imports("matplotlib")
    except (ImportError, ValueError):
        return False


def _imports(name: str) -> bool:
    try:
        __import__(name)
    except ImportError:
        return False
    return True


def require_matplotlib(option: str) -> None:
    """Refuse a plotting option before the run when matplotlib is missing."""
    if not matplotlib_available():
        raise UsageError(
            f"ssmp: {option}: plotting needs matplotlib, which is not installed: "
            "pip install 'ssmp[plot]' (or leave the option out)"
        )


def check_bus_spec(spec: str | None, option: str = "--bus") -> dict[str, str] | None:
    """Parse ``INTERFACE[:CHANNEL]``; refuse an interface python-can does not know (exit 2) and
    a SocketCAN channel this host does not have (exit 1), before any process starts."""
    if spec is None:
        return None
    import can.interfaces

    from firmware_py.runtime.buses import BusSpecError, parse_bus_spec

    try:
        section = parse_bus_spec(spec)
    except BusSpecError as exc:
        raise UsageError(f"ssmp: {exc}") from None
    interface = section["interface"]
    if interface not in can.interfaces.VALID_INTERFACES:
        known = ", ".join(sorted(can.interfaces.VALID_INTERFACES))
        raise UsageError(f"ssmp: {option} {spec}: unknown interface {interface!r} (known: {known})")
    if interface == "socketcan":
        channel = section.get("channel", "")
        if not Path("/sys/class/net", channel).exists():
            raise HostError(
                f"ssmp: {option} {spec}: this host has no socketcan interface {channel!r} "
                "(no SocketCAN or the link is not up: ip link add dev vcan0 type vcan)"
            )
    return section


def _key_of(detail: str) -> str:
    """The dotted key a config message starts with (``a.b[2]: ...`` → ``a.b``)."""
    return detail.split(":", 1)[0].split("[", 1)[0].strip()


def blame_cli(
    exc: ConfigError,
    source: str,
    overrides: Mapping[str, Any],
    given: Mapping[str, str],
) -> Exception:
    """``exc`` re-worded for the command line: when a key it involves came from an option,
    blame that option as the user typed it (``--rate 2000: ...``), not the config file.

    ``overrides`` is the nested override tree; ``given`` maps option → text as typed."""
    detail = str(exc).removeprefix(f"{source}: ")
    keys: Iterable[str] = exc.keys or (_key_of(detail),)
    for key in keys:
        option = OPTION_OF_KEY.get(key)
        if option is None or option not in given or not _overridden(overrides, key):
            continue
        text = given[option]
        if option == "--trajectory" and detail.startswith(str(Path(text).resolve())):
            return UsageError(f"ssmp: --trajectory {detail}")
        return UsageError(f"ssmp: {option} {text}: {detail}")
    return exc


def _overridden(overrides: Mapping[str, Any], key: str) -> bool:
    node: Any = overrides
    for part in key.split("."):
        if not isinstance(node, Mapping) or part not in node:
            return False
        node = node[part]
    return True
