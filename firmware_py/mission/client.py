"""``ssmp ctl VERB …``: the command-line client of the mission socket.

    ssmp ctl status
    ssmp ctl load paths/lap.csv                 # a waypoint CSV (sent as an absolute path)
    ssmp ctl load '{"kind": "circle", "circle": {"radius": 5.0}}'   # a trajectory spec
    ssmp ctl start | pause | resume | stop | reset

The socket is ``--socket PATH``, else ``runtime.mission.socket_path`` of ``--config FILE``,
else ``$SSMP_MISSION_SOCKET``, else /run/ssmp/mission.sock. The reply is printed as one JSON
line. Exit status: 0 ok, 1 the daemon refused the request (its error is printed on stderr),
2 usage or connection error (one line on stderr).
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from firmware_py.mission.verbs import VERBS

DEFAULT_SOCKET_PATH = "/run/ssmp/mission.sock"
SOCKET_ENV = "SSMP_MISSION_SOCKET"
MAX_REPLY_BYTES = 1 << 20
EXIT_OK, EXIT_REFUSED, EXIT_USAGE = 0, 1, 2


class CtlError(Exception):
    """Usage or connection problem; the message is one line."""


def request(path: str | Path, payload: dict[str, Any], timeout_s: float = 2.0) -> dict[str, Any]:
    """Send one request to the mission socket at ``path`` and return the decoded reply."""
    deadline = time.monotonic() + timeout_s
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as sock:
        sock.settimeout(timeout_s)
        try:
            sock.connect(str(path))
            sock.sendall(json.dumps(payload).encode() + b"\n")
            reply = bytearray()
            while b"\n" not in reply:
                sock.settimeout(max(1e-3, deadline - time.monotonic()))
                chunk = sock.recv(65536)
                if not chunk:
                    raise CtlError(f"{path}: the daemon closed the connection without a reply")
                reply += chunk
                if len(reply) > MAX_REPLY_BYTES:
                    raise CtlError(f"{path}: reply longer than {MAX_REPLY_BYTES} bytes")
        except TimeoutError:
            raise CtlError(f"{path}: no reply within {timeout_s:g} s") from None
        except FileNotFoundError:
            raise CtlError(f"{path}: no mission socket (is `ssmp run` up?)") from None
        except OSError as exc:
            raise CtlError(f"{path}: {exc.strerror or exc}") from None
    try:
        decoded = json.loads(reply[: reply.index(b"\n")])
    except json.JSONDecodeError as exc:
        raise CtlError(f"{path}: reply is not JSON ({exc.msg})") from None
    if not isinstance(decoded, dict):
        raise CtlError(f"{path}: reply is not a JSON object")
    return decoded


def build_request(verb: str, argument: str | None) -> dict[str, Any]:
    """The request object for ``verb`` (``argument``: load's CSV path or JSON spec)."""
    if verb != "load":
        if argument is not None:
            raise CtlError(f"ssmp ctl {verb}: takes no argument, got {argument!r}")
        return {"verb": verb}
    if argument is None:
        raise CtlError("ssmp ctl load: needs a CSV path or a JSON trajectory spec")
    if argument.lstrip().startswith("{"):
        try:
            spec = json.loads(argument)
        except json.JSONDecodeError as exc:
            raise CtlError(f"ssmp ctl load: the spec is not JSON: {exc.msg}") from None
        return {"verb": "load", "trajectory": spec}
    return {"verb": "load", "path": str(Path(argument).expanduser().resolve())}


def socket_path(explicit: str | None, config: Path | None) -> str:
    """Where the mission socket is (see the module docstring for the order)."""
    if explicit:
        return explicit
    if config is not None:
        from firmware_py.config import ConfigError, load_settings

        try:
            configured = load_settings(config).runtime.mission.socket_path
        except ConfigError as exc:
            raise CtlError(f"ssmp ctl: {exc}") from None
        if configured:
            return str(configured)
        raise CtlError(f"ssmp ctl: {config}: runtime.mission.socket_path is null (socket off)")
    return os.environ.get(SOCKET_ENV) or DEFAULT_SOCKET_PATH


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ssmp ctl", description="Send one request to the daemon's mission socket."
    )
    parser.add_argument("verb", choices=VERBS)
    parser.add_argument("argument", nargs="?", help="load: a CSV path or a JSON trajectory spec")
    parser.add_argument("--socket", help=f"socket path (default {DEFAULT_SOCKET_PATH})")
    parser.add_argument("--config", type=Path, help="take runtime.mission.socket_path from it")
    parser.add_argument("--timeout", type=float, default=2.0, help="reply timeout, s")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``ssmp ctl``; returns the exit status."""
    parser = _parser()
    try:
        args = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
    except SystemExit as exc:  # argparse printed its one-line usage error
        return EXIT_OK if exc.code == 0 else EXIT_USAGE
    try:
        if not args.timeout > 0:
            raise CtlError(f"ssmp ctl: --timeout must be > 0 s, got {args.timeout!r}")
        payload = build_request(args.verb, args.argument)
        reply = request(socket_path(args.socket, args.config), payload, args.timeout)
    except CtlError as exc:
        print(str(exc), file=sys.stderr)
        return EXIT_USAGE
    print(json.dumps(reply, separators=(",", ":")))
    if reply.get("ok") is True:
        return EXIT_OK
    print(f"ssmp ctl {args.verb}: refused: {reply.get('error')}", file=sys.stderr)
    return EXIT_REFUSED
