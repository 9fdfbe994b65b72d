#!/usr/bin/env python3
"""Run a command where real SocketCAN (vcan0, vcan1) exists, even on a kernel without CAN.

On a host whose kernel has vcan, the links are brought up and the command runs directly. On a
host without it (no PF_CAN), the command runs inside Debian's user-mode Linux (UML) kernel, an
ordinary process whose root file system is the host's ``/`` (hostfs), so the caller's checkout,
virtualenv and cwd are usable unchanged; vcan, can-raw, can-bcm, can-gw and vxcan are loaded
there. The UML kernel, a newer glibc for it and the CAN modules are fetched once with
``apt-get download`` (pinned versions, SHA-256 checked) into a cache directory.

CLI::

    python tools/vcan_run.py [--cache-dir D] [--timeout S] [--mem 512M] -- CMD ARGS...

Python API: ``run_in_vcan(cmd, timeout=...)`` returns a ``subprocess.CompletedProcess`` subclass.
Stdlib only; see docs/vcan.md.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import fcntl
import glob
import hashlib
import json
import math
import os
import platform
import re
import selectors
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path

# --------------------------------------------------------------------------------------------
# Pinned inputs (docs/vcan.md). Bump version and SHA-256 together when a pin leaves Debian.
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class PackagePin:
    """One Debian binary package fetched for the UML bundle.

    ``sha256`` is the hash of the .deb as published in the package index; ``None`` only for a
    version overridden through the environment, which is then checked against the index alone.
    """

    name: str
    version: str
    sha256: str | None


UML_PIN = PackagePin(
    "user-mode-linux",
    "7.2um1",
    "f947c9244fd79d481299df2ad68961f6b3b7703bff38c4b0e726f861161da62c",
)
LIBC_PIN = PackagePin(
    "libc6",
    "2.41-12+deb13u5",
    "b59b0625cd1a791375d40dab23a4d5d3d0641e3d0a773501becdc3725b7f99cf",
)
# Suites searched with the private apt state: the kernel is in forky (and sid), glibc in trixie.
DEBIAN_SUITES = ("forky", "sid", "trixie")
FALLBACK_MIRROR = "http://deb.debian.org/debian"
LIBC_FILES = ("ld-linux-x86-64.so.2", "libc.so.6")
REQUIRED_MODULES = ("can", "can-raw", "can-bcm", "can-gw", "vcan", "vxcan")
# Kept when present: J1939/ISO-TP, and netem + the canid ematch for tc-based fault injection.
OPTIONAL_MODULES = ("can-j1939", "can-isotp", "sch_netem", "cls_basic", "em_canid")
DEFAULT_LINKS = ("vcan0", "vcan1")
MANIFEST_FORMAT = 1
EXIT_TIMEOUT = 124
EXIT_RUNNER_ERROR = 125
TOOL_PATH_EXTRA = ("/usr/local/sbin", "/usr/sbin", "/sbin")
GUEST_INIT = Path(__file__).resolve().with_name("vcan_guest_init.sh")
SAFE_PATH = re.compile(r"[A-Za-z0-9._/+-]+")
LINK_NAME = re.compile(r"[A-Za-z0-9_.-]{1,15}")
MEM_SIZE = re.compile(r"[1-9][0-9]*[KMG]?")

Log = Callable[[str], None]


# --------------------------------------------------------------------------------------------
# Errors: each carries one line that names what failed.
# --------------------------------------------------------------------------------------------


class VcanRunError(Exception):
    """Base class: the runner itself failed (not the command). ``str()`` is one line."""


class UnsupportedHostError(VcanRunError):
    """The host cannot run the UML kernel (architecture, missing apt/dpkg)."""


class HostToolMissingError(VcanRunError):
    """A host tool (patchelf, kmod, iproute2) is missing and could not be installed."""


class NetworkError(VcanRunError):
    """The Debian mirror could not be reached and nothing usable is cached."""


class PackageNotFoundError(VcanRunError):
    """A pinned package version is not in the mirror's suites."""


class IntegrityError(VcanRunError):
    """A download or index hash does not match its pin."""


class AptError(VcanRunError):
    """apt-get failed for another reason (signatures, disk, ...)."""


class BootFailedError(VcanRunError):
    """The guest did not boot or did not report the command's exit status."""


class VcanSetupError(VcanRunError):
    """vcan links could not be brought up on a host that has vcan."""


def _one_line(text: str, limit: int = 400) -> str:
    """Collapse whitespace/newlines of ``text`` into one line of at most ``limit`` characters."""
    line = " | ".join(part.strip() for part in text.replace("\r", "").splitlines() if part.strip())
    return line if len(line) <= limit else line[: limit - 3] + "..."


def _stderr_log(message: str) -> None:
    print(f"vcan-run: {message}", file=sys.stderr, flush=True)


# --------------------------------------------------------------------------------------------
# Host inspection
# --------------------------------------------------------------------------------------------


def check_architecture(machine: str | None = None) -> None:
    """Raise UnsupportedHostError unless the host (``platform.machine()``) is x86_64."""
    arch = machine if machine is not None else platform.machine()
    if arch not in ("x86_64", "amd64"):
        raise UnsupportedHostError(
            f"host architecture {arch!r} is not supported: the UML bundle is x86_64 (amd64) only"
        )


def find_tool(name: str) -> str | None:
    """Absolute path of host tool ``name`` on PATH or in the sbin directories, else None."""
    search = os.pathsep.join([os.environ.get("PATH", os.defpath), *TOOL_PATH_EXTRA])
    return shutil.which(name, path=search)


def _is_root() -> bool:
    return os.geteuid() == 0


def ensure_host_tools(tools: Mapping[str, str], log: Log) -> dict[str, str]:
    """Return ``{tool: path}`` for ``tools`` (tool -> Debian package), installing missing ones.

    Missing tools are installed with the host's apt-get when running as root; otherwise
    HostToolMissingError names the exact command to run.
    """
    missing = sorted({pkg for tool, pkg in tools.items() if find_tool(tool) is None})
    if missing:
        command = "apt-get install -y --no-install-recommends " + " ".join(missing)
        if not _is_root() or find_tool("apt-get") is None:
            names = ", ".join(t for t, p in tools.items() if p in missing)
            raise HostToolMissingError(
                f"{names} missing on this host; install with: sudo {command}"
            )
        log(f"installing host packages: {' '.join(missing)}")
        _apt_install_host(missing, command)
    paths: dict[str, str] = {}
    for tool in tools:
        path = find_tool(tool)
        if path is None:
            raise HostToolMissingError(
                f"{tool} still missing after installing {tools[tool]}; install it by hand"
            )
        paths[tool] = path
    return paths


def _apt_install_host(packages: Sequence[str], command: str) -> None:
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    install = ["apt-get", "install", "-y", "--no-install-recommends", *packages]
    result = subprocess.run(install, env=env, capture_output=True, text=True, check=False)
    if result.returncode != 0:
        # The host's package lists may be missing or stale: refresh once and retry.
        subprocess.run(["apt-get", "update"], env=env, capture_output=True, check=False)
        result = subprocess.run(install, env=env, capture_output=True, text=True, check=False)
    if result.returncode != 0:
        last = _one_line(result.stderr or result.stdout, 200)
        raise HostToolMissingError(f"'{command}' failed ({last}); run it by hand")


# --------------------------------------------------------------------------------------------
# Debian mirror discovery and the private apt state
# --------------------------------------------------------------------------------------------

DEBIAN_SUITE_NAMES = frozenset(
    {
        "buster",
        "bullseye",
        "bookworm",
        "trixie",
        "forky",
        "duke",
        "sid",
        "oldoldstable",
        "oldstable",
        "stable",
        "testing",
        "unstable",
        "experimental",
    }
)


def _is_debian_main_archive(uri: str, suites: Iterable[str]) -> bool:
    if not uri.startswith(("http://", "https://")) or "security" in uri:
        return False
    bases = {s.split("-")[0].split("/")[0] for s in suites}
    return bool(bases & DEBIAN_SUITE_NAMES) and not any("security" in s for s in suites)


def _one_line_sources(text: str) -> list[tuple[str, list[str]]]:
    entries = []
    for raw in text.splitlines():
        words = raw.split("#", 1)[0].split()
        if not words or words[0] != "deb":
            continue
        words = words[1:]
        if words and words[0].startswith("["):
            while words and not words[0].endswith("]"):
                words.pop(0)
            words = words[1:]
        if len(words) >= 2:
            entries.append((words[0], [words[1]]))
    return entries


def _deb822_sources(text: str) -> list[tuple[str, list[str]]]:
    entries = []
    for stanza in re.split(r"\n\s*\n", text):
        fields: dict[str, str] = {}
        for raw in stanza.splitlines():
            line = raw.split("#", 1)[0] if raw.lstrip().startswith("#") else raw
            if ":" in line and not line[:1].isspace():
                key, value = line.split(":", 1)
                fields[key.strip().lower()] = value.strip()
        if "deb" not in fields.get("types", "").split():
            continue
        if fields.get("enabled", "yes").lower() == "no":
            continue
        suites = fields.get("suites", "").split()
        entries.extend((uri, suites) for uri in fields.get("uris", "").split())
    return entries


def discover_debian_mirror(source_files: Iterable[Path] | None = None) -> str:
    """Base URL of the Debian archive the host's apt uses (same host name for extra suites).

    Reads ``/etc/apt/sources.list`` and ``/etc/apt/sources.list.d/*.list|*.sources`` unless
    ``source_files`` is given; env ``SSMP_VCAN_MIRROR`` overrides; falls back to
    ``http://deb.debian.org/debian`` when the host lists no Debian archive (e.g. Ubuntu).
    """
    override = os.environ.get("SSMP_VCAN_MIRROR")
    if override:
        return override.rstrip("/")
    if source_files is None:
        source_files = [Path("/etc/apt/sources.list")]
        source_files += sorted(Path("/etc/apt/sources.list.d").glob("*.list"))
        source_files += sorted(Path("/etc/apt/sources.list.d").glob("*.sources"))
    for path in source_files:
        try:
            text = path.read_text(encoding="utf-8", errors="replace")
        except OSError:
            continue
        parse = _deb822_sources if path.suffix == ".sources" else _one_line_sources
        for uri, suites in parse(text):
            if _is_debian_main_archive(uri, suites):
                return uri.rstrip("/")
    return FALLBACK_MIRROR


NETWORK_PATTERNS = (
    "could not resolve",
    "temporary failure resolving",
    "could not connect",
    "connection refused",
    "connection failed",
    "connection timed out",
    "network is unreachable",
    "no route to host",
    "unable to connect",
)


def classify_apt_failure(output: str, what: str, mirror: str) -> VcanRunError:
    """Turn apt-get output (stdout+stderr) of a failed ``what`` into a typed one-line error."""
    lower = output.lower()
    lines = [ln.strip() for ln in output.splitlines() if ln.strip()]
    network_lines = [ln for ln in lines if any(p in ln.lower() for p in NETWORK_PATTERNS)]
    flagged = [ln for ln in lines if ln.startswith(("E:", "Err:", "W:"))]
    detail = _one_line((network_lines or flagged or [_one_line(output, 200)])[0], 240)
    if network_lines:
        return NetworkError(
            f"cannot reach the Debian mirror {mirror} during {what} and no usable cache exists "
            f"({detail}); set SSMP_VCAN_MIRROR or pre-fill the cache on a machine with network"
        )
    if "was not found" in lower or "unable to locate package" in lower:
        return PackageNotFoundError(
            f"{what}: package not found in suites {', '.join(DEBIAN_SUITES)} of {mirror} "
            f"({detail}); the pin in tools/vcan_run.py needs a bump"
        )
    if "no_pubkey" in lower or "not signed" in lower or "gpg error" in lower:
        return AptError(
            f"{what}: signature check failed ({detail}); install a current debian-archive-keyring"
        )
    return AptError(f"{what} failed ({detail})")


@dataclasses.dataclass(frozen=True)
class PrivateApt:
    """apt-get/apt-cache with a private state directory (host lists and cache untouched)."""

    state_dir: Path
    mirror: str

    @property
    def options(self) -> list[str]:
        """The ``-o`` options that redirect every piece of apt state into ``state_dir``."""
        state = self.state_dir
        opts = {
            "Dir::Etc::SourceList": str(state / "sources.list"),
            "Dir::Etc::SourceParts": "/dev/null",
            "Dir::Etc::Preferences": "/dev/null",
            "Dir::Etc::PreferencesParts": "/dev/null",
            "Dir::State::Lists": str(state / "lists"),
            "Dir::State::status": "/dev/null",
            "Dir::Cache": str(state / "cache"),
            "APT::Architecture": "amd64",
            "APT::Architectures": "amd64",
            "Acquire::Languages": "none",
            "Acquire::Retries": "2",
            "Acquire::http::Timeout": "30",
        }
        if _is_root():
            # The state lives in the caller's cache dir, which the _apt sandbox user cannot write.
            opts["APT::Sandbox::User"] = "root"
        return [arg for key, value in opts.items() for arg in ("-o", f"{key}={value}")]

    def prepare(self) -> None:
        """Create the state tree and the sources.list naming the suites DEBIAN_SUITES."""
        for sub in ("lists/partial", "cache/archives/partial", "debs"):
            (self.state_dir / sub).mkdir(parents=True, exist_ok=True)
        lines = [f"deb [arch=amd64] {self.mirror} {suite} main" for suite in DEBIAN_SUITES]
        (self.state_dir / "sources.list").write_text("\n".join(lines) + "\n", encoding="utf-8")

    def _run(self, args: Sequence[str], what: str, cwd: Path | None = None) -> str:
        try:
            result = subprocess.run(
                [args[0], *self.options, *args[1:]],
                cwd=cwd,
                capture_output=True,
                text=True,
                timeout=900,
                check=False,
            )
        except subprocess.TimeoutExpired as exc:
            raise NetworkError(f"{what} against {self.mirror} timed out after 900 s") from exc
        output = result.stdout + "\n" + result.stderr
        if result.returncode != 0 or re.search(r"^(Err:|E:)", output, re.MULTILINE):
            raise classify_apt_failure(output, what, self.mirror)
        if re.search(r"^W: (Failed to fetch|GPG error|Some index files)", output, re.MULTILINE):
            raise classify_apt_failure(output, what, self.mirror)
        return result.stdout

    def update(self) -> None:
        """Fetch the package lists of DEBIAN_SUITES (signatures checked by apt)."""
        self._run(["apt-get", "-q", "update"], "apt-get update")

    def index_sha256(self, pin: PackagePin) -> str:
        """SHA-256 of ``pin``'s .deb as the (signed) package index states it."""
        what = f"apt-cache show {pin.name}={pin.version}"
        stanza = self._run(["apt-cache", "show", f"{pin.name}={pin.version}"], what)
        match = re.search(r"^SHA256:\s*([0-9a-f]{64})\s*$", stanza, re.MULTILINE)
        if match is None:
            raise AptError(f"{what}: the index gives no SHA256 for {pin.name} {pin.version}")
        return match.group(1)

    def download(self, pin: PackagePin) -> Path:
        """Download ``pin``'s .deb into ``state_dir/debs`` and return its path."""
        debs = self.state_dir / "debs"
        for stale in debs.glob(f"{pin.name}_*.deb"):
            stale.unlink()
        what = f"apt-get download {pin.name}={pin.version}"
        self._run(["apt-get", "-q", "download", f"{pin.name}={pin.version}"], what, cwd=debs)
        found = sorted(debs.glob(f"{pin.name}_*.deb"))
        if len(found) != 1:
            raise AptError(f"{what} left {len(found)} files in {debs}, expected one .deb")
        return found[0]


# --------------------------------------------------------------------------------------------
# The cached bundle: patched linux.uml, its glibc, the trimmed CAN module tree, a manifest
# --------------------------------------------------------------------------------------------


def sha256_file(path: Path) -> str:
    """Hex SHA-256 of the file at ``path``."""
    digest = hashlib.sha256()
    with path.open("rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def default_cache_dir() -> Path:
    """``$SSMP_VCAN_CACHE`` if set, else ``~/.cache/ssmp-vcan``."""
    env = os.environ.get("SSMP_VCAN_CACHE")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "ssmp-vcan"


def current_pins() -> tuple[PackagePin, PackagePin]:
    """The pins in force: UML_PIN/LIBC_PIN, or env SSMP_VCAN_UML_VERSION/LIBC_VERSION overrides."""
    pins = []
    for pin, var in ((UML_PIN, "SSMP_VCAN_UML_VERSION"), (LIBC_PIN, "SSMP_VCAN_LIBC_VERSION")):
        version = os.environ.get(var)
        overridden = version and version != pin.version
        pins.append(PackagePin(pin.name, version, None) if overridden else pin)
    return pins[0], pins[1]


@dataclasses.dataclass(frozen=True)
class Bundle:
    """An installed, verified UML bundle.

    ``kernel``: the patched linux.uml; ``module_root``: the directory given to ``modprobe -d``
    (holds ``lib/modules/<kernel_release>``); ``installed_now``: this call downloaded it.
    """

    root: Path
    kernel_release: str
    installed_now: bool

    @property
    def kernel(self) -> Path:
        return self.root / "linux.uml"

    @property
    def module_root(self) -> Path:
        return self.root / "modules"


def bundle_dir_for(cache_dir: Path, pins: tuple[PackagePin, PackagePin]) -> Path:
    """Versioned bundle directory inside ``cache_dir`` for ``pins``."""
    uml, libc = pins
    return cache_dir / f"uml-{uml.version}_libc6-{libc.version}"


def bundle_file_problem(root: Path) -> str | None:
    """Why the bundle at ``root`` is unusable (missing manifest, missing or altered file), or None.

    Checks every file listed in ``root/manifest.json`` against its recorded SHA-256.
    """
    try:
        manifest = json.loads((root / "manifest.json").read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        return f"no readable manifest ({exc.__class__.__name__})"
    if manifest.get("format") != MANIFEST_FORMAT or not isinstance(manifest.get("files"), dict):
        return "manifest has another format"
    for rel, expected in manifest["files"].items():
        path = root / rel
        if not path.is_file():
            return f"{rel} is missing"
        if sha256_file(path) != expected:
            return f"{rel} fails its SHA-256 check"
    return None


def bundle_problem(root: Path, pins: tuple[PackagePin, PackagePin]) -> str | None:
    """Like bundle_file_problem, and also that the bundle was built for ``root`` and ``pins``."""
    problem = bundle_file_problem(root)
    if problem is not None:
        return problem
    manifest = json.loads((root / "manifest.json").read_text(encoding="utf-8"))
    if manifest.get("bundle_dir") != str(root):
        return f"it was built for {manifest.get('bundle_dir')} (interpreter path is absolute)"
    wanted = {pin.name: pin.version for pin in pins}
    if manifest.get("packages", {}) != wanted:
        return f"it holds {manifest.get('packages')}, wanted {wanted}"
    return None


def _read_bundle(root: Path, installed_now: bool) -> Bundle:
    manifest = json.loads((root / "manifest.json").read_text(encoding="utf-8"))
    return Bundle(root, manifest["kernel_release"], installed_now)


def _module_name(path: str) -> str:
    base = path.rsplit("/", 1)[-1]
    base = re.sub(r"\.ko(\.(xz|zst|gz))?$", "", base)
    return base.replace("_", "-")


def select_modules(modules_dep: str) -> list[str]:
    """Relative .ko paths for REQUIRED_MODULES, present OPTIONAL_MODULES and their dependencies.

    ``modules_dep`` is the text of ``modules.dep``. Raises BootFailedError if a required module
    is absent.
    """
    deps: dict[str, list[str]] = {}
    by_name: dict[str, str] = {}
    for line in modules_dep.splitlines():
        if ":" not in line:
            continue
        module, rest = line.split(":", 1)
        deps[module] = rest.split()
        by_name[_module_name(module)] = module
    wanted = []
    for name in REQUIRED_MODULES + OPTIONAL_MODULES:
        key = name.replace("_", "-")
        if key in by_name:
            wanted.append(by_name[key])
        elif name in REQUIRED_MODULES:
            raise BootFailedError(f"the UML kernel package has no module {name!r} in modules.dep")
    selected: list[str] = []
    stack = list(wanted)
    while stack:
        module = stack.pop()
        if module in selected:
            continue
        selected.append(module)
        stack.extend(deps.get(module, []))
    return sorted(selected)


def _extract_deb(deb: Path, dest: Path) -> None:
    result = subprocess.run(
        ["dpkg-deb", "-x", str(deb), str(dest)], capture_output=True, text=True, check=False
    )
    if result.returncode != 0:
        raise AptError(f"dpkg-deb -x {deb.name} failed ({_one_line(result.stderr, 200)})")


def _checked(cmd: Sequence[str], what: str) -> None:
    result = subprocess.run(list(cmd), capture_output=True, text=True, check=False)
    if result.returncode != 0:
        raise VcanRunError(f"{what} failed ({_one_line(result.stderr or result.stdout, 240)})")


def _fetch_debs(apt: PrivateApt, pins: Sequence[PackagePin], log: Log) -> dict[str, Path]:
    apt.prepare()
    log(f"fetching package lists ({', '.join(DEBIAN_SUITES)}) from {apt.mirror}")
    apt.update()
    debs = {}
    for pin in pins:
        index_hash = apt.index_sha256(pin)
        if pin.sha256 is not None and index_hash != pin.sha256:
            raise IntegrityError(
                f"{pin.name} {pin.version}: the index SHA-256 {index_hash} differs from the pin "
                f"{pin.sha256}"
            )
        log(f"downloading {pin.name} {pin.version}")
        deb = apt.download(pin)
        actual = sha256_file(deb)
        if actual != index_hash:
            raise IntegrityError(
                f"{deb.name}: SHA-256 {actual} does not match the index value {index_hash}"
            )
        debs[pin.name] = deb
    return debs


def _assemble_bundle(
    debs: Mapping[str, Path],
    pins: tuple[PackagePin, PackagePin],
    work: Path,
    final: Path,
    tools: Mapping[str, str],
) -> Path:
    """Build the bundle tree in ``work/bundle`` (patched for its final path ``final``)."""
    uml_pin, libc_pin = pins
    _extract_deb(debs[uml_pin.name], work / "x-uml")
    _extract_deb(debs[libc_pin.name], work / "x-libc")
    bundle = work / "bundle"
    (bundle / "lib").mkdir(parents=True)
    shutil.copy2(work / "x-uml/usr/bin/linux.uml", bundle / "linux.uml")
    for name in LIBC_FILES:
        candidates = glob.glob(str(work / "x-libc/usr/lib/x86_64-linux-gnu" / name))
        candidates += glob.glob(str(work / "x-libc/lib/x86_64-linux-gnu" / name))
        if not candidates:
            raise AptError(f"{libc_pin.name} {libc_pin.version} has no {name}")
        shutil.copy(candidates[0], bundle / "lib" / name)  # follows symlinks: real content
    releases = sorted(p.name for p in (work / "x-uml/usr/lib/uml/modules").iterdir())
    if len(releases) != 1:
        raise AptError(f"{uml_pin.name}: expected one module tree, found {releases}")
    release = releases[0]
    source = work / "x-uml/usr/lib/uml/modules" / release
    target = bundle / "modules/lib/modules" / release
    target.mkdir(parents=True)
    selected = select_modules((source / "modules.dep").read_text(encoding="utf-8"))
    for rel in selected:
        (target / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(source / rel, target / rel)
    for index in ("modules.order", "modules.builtin", "modules.builtin.modinfo"):
        if (source / index).is_file():
            shutil.copy2(source / index, target / index)
    # Newer kmod builds look under <root>/usr/lib/modules: point that at the same tree.
    (bundle / "modules/usr/lib").mkdir(parents=True)
    (bundle / "modules/usr/lib/modules").symlink_to("../../lib/modules")
    _checked([tools["depmod"], "-b", str(bundle / "modules"), release], "depmod -b")
    _checked(
        [
            tools["patchelf"],
            "--set-interpreter",
            str(final / "lib" / LIBC_FILES[0]),
            "--set-rpath",
            str(final / "lib"),
            str(bundle / "linux.uml"),
        ],
        "patchelf linux.uml",
    )
    files = {
        str(path.relative_to(bundle)): sha256_file(path)
        for path in sorted(bundle.rglob("*"))
        if path.is_file() and not path.is_symlink()
    }
    manifest = {
        "format": MANIFEST_FORMAT,
        "bundle_dir": str(final),
        "kernel_release": release,
        "packages": {pin.name: pin.version for pin in pins},
        "deb_sha256": {name: sha256_file(path) for name, path in debs.items()},
        "modules": selected,
        "files": files,
    }
    (bundle / "manifest.json").write_text(json.dumps(manifest, indent=1) + "\n", encoding="utf-8")
    return bundle


@contextlib.contextmanager
def _locked(path: Path):
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("a") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def ensure_bundle(cache_dir: Path | None = None, log: Log = _stderr_log) -> Bundle:
    """Return the verified UML bundle in ``cache_dir``, downloading and building it if needed.

    Idempotent: a valid cache is only hashed (no network). A corrupt or stale cache is rebuilt.
    Builds under an exclusive lock on ``cache_dir/.lock``; the apt state is removed afterwards.
    """
    check_architecture()
    cache_dir = (cache_dir or default_cache_dir()).expanduser().absolute()
    pins = current_pins()
    final = bundle_dir_for(cache_dir, pins)
    if final.is_dir() and bundle_problem(final, pins) is None:
        return _read_bundle(final, installed_now=False)
    with _locked(cache_dir / ".lock"):
        problem = bundle_problem(final, pins) if final.exists() else None
        if final.exists() and problem is None:
            return _read_bundle(final, installed_now=False)
        if problem is not None:
            log(f"cached bundle {final} is unusable ({problem}); rebuilding")
        for tool in ("apt-get", "dpkg-deb"):
            if find_tool(tool) is None:
                raise UnsupportedHostError(
                    f"{tool} not found: installing the UML kernel needs a Debian-based host"
                )
        tools = ensure_host_tools({"patchelf": "patchelf", "depmod": "kmod"}, log)
        log(f"installing the UML kernel into {final}")
        started = time.monotonic()
        apt = PrivateApt(cache_dir / "apt-state", discover_debian_mirror())
        work = Path(tempfile.mkdtemp(prefix=".build-", dir=cache_dir))
        try:
            debs = _fetch_debs(apt, pins, log)
            bundle = _assemble_bundle(debs, pins, work, final, tools)
            if final.exists():
                shutil.rmtree(final)
            bundle.rename(final)
        finally:
            shutil.rmtree(work, ignore_errors=True)
            shutil.rmtree(apt.state_dir, ignore_errors=True)
        problem = bundle_problem(final, pins)
        if problem is not None:
            raise IntegrityError(f"freshly built bundle {final} fails verification: {problem}")
        log(f"installed in {time.monotonic() - started:.1f} s")
        return _read_bundle(final, installed_now=True)


# --------------------------------------------------------------------------------------------
# Running a command: shared result type and I/O pump
# --------------------------------------------------------------------------------------------


class VcanCompletedProcess(subprocess.CompletedProcess):
    """CompletedProcess plus ``mode`` ("native" or "uml"), ``timed_out`` and ``message``.

    ``returncode`` is the command's exit status, 124 on timeout, 128+N if the runner was
    stopped by signal N. ``message`` is the runner's own one-line note (timeout, signal) or "".
    """

    def __init__(
        self,
        args: Sequence[str],
        returncode: int,
        stdout: bytes | str | None,
        stderr: bytes | str | None,
        *,
        mode: str,
        timed_out: bool = False,
        message: str = "",
    ) -> None:
        super().__init__(list(args), returncode, stdout, stderr)
        self.mode = mode
        self.timed_out = timed_out
        self.message = message


Sink = Callable[[bytes], None]


@dataclasses.dataclass
class _Outcome:
    timed_out: bool
    signal_number: int | None


class _SignalForwarder:
    """While active, forwards SIGINT/SIGTERM/SIGHUP to a target callable (main thread only)."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)

    def __init__(self, deliver: Callable[[int], None], enabled: bool) -> None:
        self.deliver = deliver
        self.enabled = enabled
        self.received: int | None = None
        self._previous: dict[int, object] = {}

    def _handle(self, signum: int, _frame: object) -> None:
        self.received = signum
        self.deliver(signum)

    def __enter__(self) -> _SignalForwarder:
        if self.enabled:
            for signum in self.SIGNALS:
                self._previous[signum] = signal.signal(signum, self._handle)
        return self

    def __exit__(self, *_exc: object) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)  # type: ignore[arg-type]


OUTPUT_GRACE_S = 5.0


def _pump(
    proc: subprocess.Popen,
    streams: Sequence[tuple[int, Sink]],
    deadline: float,
    kill: Callable[[int], None],
    forwarder: _SignalForwarder,
) -> _Outcome:
    """Copy ``streams`` (read fd, sink) until EOF and ``proc`` exits; kill it at ``deadline``."""
    selector = selectors.DefaultSelector()
    for fd, sink in streams:
        os.set_blocking(fd, False)
        selector.register(fd, selectors.EVENT_READ, sink)
    timed_out = False
    grace_until: float | None = None
    exited_at: float | None = None
    try:
        while selector.get_map() or proc.poll() is None:
            now = time.monotonic()
            if not timed_out and now >= deadline:
                timed_out = True
                kill(signal.SIGKILL)
            if exited_at is None and proc.poll() is not None:
                exited_at = now
            if exited_at is not None and now - exited_at > OUTPUT_GRACE_S:
                break  # a background child of the command still holds the output open
            if forwarder.received is not None and grace_until is None:
                grace_until = now + 5.0
            if grace_until is not None and now >= grace_until and proc.poll() is None:
                kill(signal.SIGKILL)
            if not selector.get_map():
                time.sleep(0.01)
                continue
            wait = max(0.0, min(deadline - now, 0.25)) if not timed_out else 0.25
            for key, _ in selector.select(wait):
                try:
                    chunk = os.read(key.fd, 1 << 16)
                except BlockingIOError:
                    continue
                if chunk:
                    key.data(chunk)
                else:
                    selector.unregister(key.fd)
            if timed_out and proc.poll() is not None:
                # Killed: take what is buffered, then stop even if a grandchild holds the pipe.
                for key in list(selector.get_map().values()):
                    with contextlib.suppress(BlockingIOError):
                        while chunk := os.read(key.fd, 1 << 16):
                            key.data(chunk)
                    selector.unregister(key.fd)
    finally:
        selector.close()
    proc.wait()
    return _Outcome(timed_out, forwarder.received)


def _env_script(env: Mapping[str, str]) -> str:
    lines = [
        f"export {name}={shlex.quote(value)}"
        for name, value in sorted(env.items())
        if re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name)
    ]
    return "\n".join(lines)


def _job_script(cmd: Sequence[str], cwd: str, env: Mapping[str, str]) -> str:
    """The guest's job: the caller's environment (the guest has none), cwd, then the command."""
    quoted_cwd = shlex.quote(cwd)
    return (
        "# generated by tools/vcan_run.py\n"
        f"{_env_script(env)}\n"
        "export SSMP_VCAN_GUEST=1\n"
        f'cd -- {quoted_cwd} || {{ echo "vcan-run: cannot cd to "{quoted_cwd} >&2; exit 125; }}\n'
        f"exec {' '.join(shlex.quote(arg) for arg in cmd)}\n"
    )


def _tail(path: Path, lines: int = 6) -> str:
    try:
        text = path.read_bytes().decode("utf-8", errors="replace")
    except OSError:
        return ""
    kept = [ln.strip() for ln in text.replace("\r", "").splitlines() if ln.strip()]
    return " | ".join(kept[-lines:])


JOB_PREFIX = "ssmp-vcan-job-"
JOB_LOCK = ".owner.lock"
STALE_AFTER_S = 60.0


def _remove_stale_job_dirs(base: Path) -> None:
    """Delete job dirs under ``base`` whose owner is gone (its lock is free), older than 60 s.

    A wrapper killed by SIGKILL cannot clean up; the next run does.
    """
    for job in base.glob(JOB_PREFIX + "*"):
        try:
            if time.time() - job.stat().st_mtime < STALE_AFTER_S:
                continue
            fd = os.open(job / JOB_LOCK, os.O_RDWR)
        except OSError:
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            continue  # still owned by a running wrapper
        finally:
            os.close(fd)
        shutil.rmtree(job, ignore_errors=True)


def _claim_job_dir() -> tuple[Path, int]:
    """A fresh job dir in the temp dir and the fd of its held owner lock."""
    base = Path(tempfile.gettempdir())
    _remove_stale_job_dirs(base)
    job = Path(tempfile.mkdtemp(prefix=JOB_PREFIX, dir=base))
    fd = os.open(job / JOB_LOCK, os.O_CREAT | os.O_RDWR, 0o600)
    fcntl.flock(fd, fcntl.LOCK_EX)
    return job, fd


def _pdeathsig_preexec() -> None:
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    pr_set_pdeathsig = 1
    libc.prctl(pr_set_pdeathsig, signal.SIGKILL, 0, 0, 0)


def _check_safe_path(path: str, what: str) -> None:
    if not SAFE_PATH.fullmatch(path):
        raise VcanRunError(
            f"{what} {path!r} has characters the kernel command line cannot carry; "
            "use a path of letters, digits and ._/+- (set TMPDIR)"
        )


# --------------------------------------------------------------------------------------------
# Running inside UML
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class GuestSpec:
    """What to boot: memory size (e.g. "512M"), vcan links, vcan module options."""

    mem: str = "512M"
    links: tuple[str, ...] = DEFAULT_LINKS
    vcan_options: tuple[str, ...] = ()


def uml_command_line(kernel: Path, job_dir: Path, mem: str, out_fd: int, err_fd: int) -> list[str]:
    """linux.uml argv: hostfs root, seccomp mode, consoles 0/1 -> host fd 1/2 (console log),
    consoles 2/3 -> ``out_fd``/``err_fd`` (the job's stdout/stderr), init = job_dir/init."""
    return [
        str(kernel),
        f"mem={mem}",
        "seccomp=on",
        "root=/dev/root",
        "rootfstype=hostfs",
        "rootflags=/",
        "rw",
        "quiet",
        "loglevel=0",
        "initcall_blacklist=raid6_init,calibrate_xor_blocks",
        f"uml_dir={job_dir}",
        "umid=uml",
        "con=null",
        "con0=null,fd:1",
        "con1=null,fd:2",
        f"con2=null,fd:{out_fd}",
        f"con3=null,fd:{err_fd}",
        f"init={job_dir}/init",
    ]


def _prepare_job_dir(
    job: Path, bundle: Bundle, spec: GuestSpec, cmd: Sequence[str], cwd: str, env: Mapping[str, str]
) -> None:
    if any(ch in str(bundle.module_root) for ch in "'\n"):
        raise VcanRunError(f"cache path {bundle.root} must not contain a quote or a newline")
    (job / "gdev").mkdir()
    shutil.copyfile(GUEST_INIT, job / "init")
    (job / "init").chmod(0o755)
    conf = {
        "SSMP_MODROOT": str(bundle.module_root),
        "SSMP_VCAN_OPTS": " ".join(spec.vcan_options),
        "SSMP_LINKS": " ".join(spec.links),
    }
    (job / "guest.conf").write_text(
        "".join(f"{key}={shlex.quote(value)}\n" for key, value in conf.items()), encoding="utf-8"
    )
    (job / "job.sh").write_text(
        _job_script(cmd, cwd, env), encoding="utf-8", errors="surrogateescape"
    )
    os.mkfifo(job / "stdout.fifo", 0o600)
    os.mkfifo(job / "stderr.fifo", 0o600)


def _run_uml(
    bundle: Bundle,
    spec: GuestSpec,
    cmd: Sequence[str],
    *,
    timeout: float,
    cwd: str,
    env: Mapping[str, str],
    sinks: tuple[Sink, Sink],
    forward_signals: bool,
    keep_job_dir: bool,
) -> tuple[_Outcome, int | None]:
    """Boot the guest for ``cmd``; return the outcome and the guest-reported exit status."""
    job, lock_fd = _claim_job_dir()
    try:
        _check_safe_path(str(job), "job directory")
        _prepare_job_dir(job, bundle, spec, cmd, cwd, env)
        out_r, out_w = os.pipe()
        err_r, err_w = os.pipe()
        argv = uml_command_line(bundle.kernel, job, spec.mem, out_w, err_w)
        setpriv = find_tool("setpriv")
        preexec = None
        if setpriv is not None:
            argv = [setpriv, "--pdeathsig", "KILL", "--", *argv]
        else:
            preexec = _pdeathsig_preexec
        started = time.monotonic()
        with (job / "console.log").open("wb") as console:
            proc = subprocess.Popen(
                argv,
                stdin=subprocess.DEVNULL,
                stdout=console,
                stderr=console,
                pass_fds=(out_w, err_w),
                preexec_fn=preexec,
                cwd=job,
            )
        os.close(out_w)
        os.close(err_w)

        def kill(signum: int) -> None:
            # linux.uml calls setsid(): signal its session's group, else the process itself.
            with contextlib.suppress(ProcessLookupError, PermissionError):
                if os.getpgid(proc.pid) == proc.pid:
                    os.killpg(proc.pid, signum)
                else:
                    os.kill(proc.pid, signum)

        with _SignalForwarder(kill, forward_signals) as forwarder:
            outcome = _pump(
                proc,
                ((out_r, sinks[0]), (err_r, sinks[1])),
                started + timeout,
                kill,
                forwarder,
            )
        os.close(out_r)
        os.close(err_r)
        if outcome.timed_out or outcome.signal_number is not None:
            return outcome, None
        status_file = job / "exit_code"
        status_text = status_file.read_text().strip() if status_file.exists() else ""
        if not status_text.isdigit():
            logs = [_tail(job / "guest.log"), _tail(job / "console.log")]
            tail = _one_line(" | ".join(part for part in logs if part), 500)
            raise BootFailedError(
                f"guest boot failed (linux.uml exit status {proc.returncode}, no exit code "
                f"reported); log tail: {tail or '(empty)'}"
            )
        return outcome, int(status_text)
    finally:
        if keep_job_dir:
            (job / JOB_LOCK).unlink()  # without a lock file it is never taken for stale
            _stderr_log(f"job directory kept: {job}")
        else:
            shutil.rmtree(job, ignore_errors=True)
        os.close(lock_fd)


# --------------------------------------------------------------------------------------------
# Running on a host that has vcan
# --------------------------------------------------------------------------------------------


def _ip(*args: str) -> subprocess.CompletedProcess:
    ip = find_tool("ip")
    if ip is None:
        raise HostToolMissingError(
            "ip (iproute2) not found; install with: apt-get install iproute2"
        )
    return subprocess.run([ip, *args], capture_output=True, text=True, check=False)


def _link_state(name: str) -> str | None:
    """``"up"``/``"down"`` for an existing network link ``name``, None if it does not exist."""
    shown = _ip("-o", "link", "show", "dev", name)
    if shown.returncode != 0:
        return None
    flags = re.search(r"<([^>]*)>", shown.stdout)
    return "up" if flags and "UP" in flags.group(1).split(",") else "down"


def host_has_vcan(probe_link: str = "vcan0") -> bool:
    """True if ``probe_link`` exists, or (as root) a vcan link can be created on this kernel.

    A link created by the probe is kept (it is brought up by ``bring_up_host_links``).
    """
    if find_tool("ip") is None:
        return False
    if _link_state(probe_link) is not None:
        return True
    if not _is_root():
        return False
    modprobe = find_tool("modprobe")
    if modprobe is not None:
        subprocess.run([modprobe, "-q", "vcan"], capture_output=True, check=False)
    return _ip("link", "add", probe_link, "type", "vcan").returncode == 0


def bring_up_host_links(links: Sequence[str]) -> None:
    """Create (type vcan) and set up each of ``links`` on the host; VcanSetupError on failure."""
    for name in links:
        state = _link_state(name)
        if state is None:
            added = _ip("link", "add", name, "type", "vcan")
            if added.returncode != 0:
                reason = _one_line(added.stderr, 160)
                if _is_root():
                    raise VcanSetupError(
                        f"cannot create {name} ({reason}): the host kernel lacks vcan; "
                        "use mode auto or uml"
                    )
                raise VcanSetupError(
                    f"cannot create {name} ({reason}); run as root: "
                    f"ip link add {name} type vcan && ip link set {name} up"
                )
            state = "down"
        if state == "down":
            raised = _ip("link", "set", name, "up")
            if raised.returncode != 0:
                raise VcanSetupError(
                    f"cannot set {name} up ({_one_line(raised.stderr, 160)}); run as root: "
                    f"ip link set {name} up"
                )


def _run_native(
    cmd: Sequence[str],
    *,
    timeout: float,
    cwd: str,
    env: Mapping[str, str],
    sinks: tuple[Sink, Sink],
    forward_signals: bool,
) -> tuple[_Outcome, int | None]:
    started = time.monotonic()
    try:
        proc = subprocess.Popen(
            list(cmd),
            cwd=cwd,
            env=dict(env),
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            start_new_session=True,
        )
    except FileNotFoundError:
        sinks[1](f"vcan-run: {cmd[0]}: command not found\n".encode())
        return _Outcome(False, None), 127
    except PermissionError:
        sinks[1](f"vcan-run: {cmd[0]}: permission denied\n".encode())
        return _Outcome(False, None), 126

    def kill(signum: int) -> None:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(proc.pid, signum)

    assert proc.stdout is not None and proc.stderr is not None
    with _SignalForwarder(kill, forward_signals) as forwarder:
        outcome = _pump(
            proc,
            ((proc.stdout.fileno(), sinks[0]), (proc.stderr.fileno(), sinks[1])),
            started + timeout,
            kill,
            forwarder,
        )
    # Like the guest's halt: what the command left running in its process group ends with it.
    kill(signal.SIGKILL)
    proc.stdout.close()
    proc.stderr.close()
    status = proc.returncode
    return outcome, (128 - status if status < 0 else status)


# --------------------------------------------------------------------------------------------
# Public API
# --------------------------------------------------------------------------------------------

MODES = ("auto", "native", "uml")


def _validate(cmd: Sequence[str], timeout: float, mode: str, spec: GuestSpec) -> None:
    if not cmd or not all(isinstance(arg, str) for arg in cmd):
        raise ValueError(f"cmd must be a non-empty list of strings, got {cmd!r}")
    if not (isinstance(timeout, (int, float)) and timeout > 0) or math.isnan(timeout):
        raise ValueError(f"timeout must be a positive number of seconds, got {timeout!r}")
    if mode not in MODES:
        raise ValueError(f"mode must be one of {', '.join(MODES)}, got {mode!r}")
    if not MEM_SIZE.fullmatch(spec.mem):
        raise ValueError(f"mem must look like 512M (digits, optional K/M/G), got {spec.mem!r}")
    for link in spec.links:
        if not LINK_NAME.fullmatch(link):
            raise ValueError(f"link name must be 1-15 of [A-Za-z0-9_.-], got {link!r}")
    for option in spec.vcan_options:
        if not re.fullmatch(r"[a-z_]+=[A-Za-z0-9_,.-]+", option):
            raise ValueError(f"vcan option must look like name=value, got {option!r}")


def resolve_mode(mode: str, links: Sequence[str] = DEFAULT_LINKS) -> str:
    """``"native"`` or ``"uml"`` for ``mode`` (auto: native iff the host kernel has vcan).

    Env ``SSMP_VCAN_MODE`` overrides ``auto``.
    """
    if mode == "auto":
        mode = os.environ.get("SSMP_VCAN_MODE", "auto")
        if mode not in MODES:
            raise ValueError(f"SSMP_VCAN_MODE must be one of {', '.join(MODES)}, got {mode!r}")
    if mode == "auto":
        return "native" if host_has_vcan(links[0] if links else "vcan0") else "uml"
    return mode


def run_in_vcan(
    cmd: Sequence[str],
    *,
    timeout: float,
    cache_dir: str | os.PathLike[str] | None = None,
    cwd: str | os.PathLike[str] | None = None,
    env: Mapping[str, str] | None = None,
    mode: str = "auto",
    mem: str = "512M",
    links: Sequence[str] = DEFAULT_LINKS,
    vcan_options: Sequence[str] = (),
    text: bool = False,
    stdout_sink: Sink | None = None,
    stderr_sink: Sink | None = None,
    forward_signals: bool = False,
    keep_job_dir: bool = False,
    log: Log = _stderr_log,
) -> VcanCompletedProcess:
    """Run ``cmd`` where SocketCAN links ``links`` (vcan0, vcan1) exist; capture its output.

    ``timeout`` (s, wall clock from the start of the guest or command, boot included, a first
    install of the bundle not; ``math.inf`` for none) kills the guest or the command: 124.
    ``cwd``/``env`` default to the caller's; stdin is /dev/null.
    ``mode``: "auto" (native iff the host kernel has vcan), "native" or "uml" (refused inside a
    guest: the job sees ``SSMP_VCAN_GUEST=1``, and UML does not nest). ``mem`` is the
    guest memory, ``vcan_options`` are vcan module options in the guest (e.g. "echo=1").
    With ``stdout_sink``/``stderr_sink`` output is streamed there instead of captured.
    Raises a VcanRunError subclass when the runner itself fails (one-line message).
    """
    spec = GuestSpec(mem=mem, links=tuple(links), vcan_options=tuple(vcan_options))
    _validate(cmd, timeout, mode, spec)
    run_cwd = os.fspath(cwd) if cwd is not None else os.getcwd()
    run_env = dict(os.environ if env is None else env)
    captured: tuple[bytearray, bytearray] = (bytearray(), bytearray())
    sinks = (
        stdout_sink or captured[0].extend,
        stderr_sink or captured[1].extend,
    )
    resolved = resolve_mode(mode, spec.links)
    if resolved == "native":
        bring_up_host_links(spec.links)
        outcome, status = _run_native(
            cmd,
            timeout=timeout,
            cwd=run_cwd,
            env=run_env,
            sinks=sinks,
            forward_signals=forward_signals,
        )
    else:
        if os.environ.get("SSMP_VCAN_GUEST") == "1":
            raise UnsupportedHostError(
                "already inside a vcan-run guest (SSMP_VCAN_GUEST=1), where UML cannot nest; "
                "vcan links exist here: use mode auto or native"
            )
        ensure_host_tools({"modprobe": "kmod", "ip": "iproute2", "stty": "coreutils"}, log)
        bundle = ensure_bundle(Path(cache_dir) if cache_dir is not None else None, log)
        outcome, status = _run_uml(
            bundle,
            spec,
            cmd,
            timeout=timeout,
            cwd=run_cwd,
            env=run_env,
            sinks=sinks,
            forward_signals=forward_signals,
            keep_job_dir=keep_job_dir,
        )
    message = ""
    if outcome.timed_out:
        status = EXIT_TIMEOUT
        message = f"command timed out after {timeout:g} s and was killed ({resolved} mode)"
    elif outcome.signal_number is not None:
        status = 128 + outcome.signal_number
        name = signal.Signals(outcome.signal_number).name
        target = "guest" if resolved == "uml" else "command"
        message = f"stopped by {name}, forwarded to the {target}"
    assert status is not None
    out: bytes | str = bytes(captured[0])
    err: bytes | str = bytes(captured[1])
    if text:
        out = out.decode("utf-8", errors="replace")
        err = err.decode("utf-8", errors="replace")
    return VcanCompletedProcess(
        cmd, status, out, err, mode=resolved, timed_out=outcome.timed_out, message=message
    )


# --------------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------------


def _fd_writer(fd: int) -> Sink:
    broken = False

    def write(data: bytes) -> None:
        nonlocal broken
        view = memoryview(data)
        while view and not broken:
            try:
                written = os.write(fd, view)
            except BlockingIOError:
                time.sleep(0.001)
                continue
            except BrokenPipeError:
                broken = True
                return
            view = view[written:]

    return write


def _parse_args(argv: Sequence[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="vcan-run",
        description="Run CMD where SocketCAN vcan0/vcan1 exist (inside user-mode Linux if the "
        "host kernel has no CAN). Exit status: CMD's, 124 on timeout, 125 on a runner error.",
    )
    parser.add_argument(
        "--cache-dir",
        type=Path,
        default=None,
        help="bundle cache (default: $SSMP_VCAN_CACHE or ~/.cache/ssmp-vcan)",
    )
    parser.add_argument(
        "--timeout",
        type=float,
        default=math.inf,
        help="kill the command/guest after S seconds (exit 124); default: none",
    )
    parser.add_argument("--mem", default="512M", help="guest memory (default 512M)")
    parser.add_argument(
        "--mode",
        choices=MODES,
        default="auto",
        help="auto: native vcan if the host kernel has it, else UML",
    )
    parser.add_argument(
        "--link",
        action="append",
        dest="links",
        metavar="NAME",
        help="vcan link to create (repeatable; default vcan0 and vcan1)",
    )
    parser.add_argument(
        "--vcan-option",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="vcan module option inside the guest, e.g. echo=1 (for netem)",
    )
    parser.add_argument(
        "--install-only",
        action="store_true",
        help="install/verify the cached UML bundle, print its path, run nothing",
    )
    parser.add_argument(
        "--keep-job-dir",
        action="store_true",
        help="keep the job directory (console/guest logs) for debugging",
    )
    parser.add_argument("cmd", nargs=argparse.REMAINDER, help="-- CMD ARGS...")
    args = parser.parse_args(list(argv))
    if args.cmd and args.cmd[0] == "--":
        args.cmd = args.cmd[1:]
    if not args.install_only and not args.cmd:
        parser.error("no command given: vcan-run [options] -- CMD ARGS...")
    return args


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point; returns the exit status (command's, 124 timeout, 125 runner error)."""
    args = _parse_args(sys.argv[1:] if argv is None else argv)
    try:
        if args.install_only:
            started = time.monotonic()
            bundle = ensure_bundle(args.cache_dir)
            state = "installed" if bundle.installed_now else "verified"
            _stderr_log(f"{state} {bundle.root} in {time.monotonic() - started:.2f} s")
            return 0
        result = run_in_vcan(
            args.cmd,
            timeout=args.timeout,
            cache_dir=args.cache_dir,
            mode=args.mode,
            mem=args.mem,
            links=tuple(args.links) if args.links else DEFAULT_LINKS,
            vcan_options=args.vcan_option,
            stdout_sink=_fd_writer(1),
            stderr_sink=_fd_writer(2),
            forward_signals=True,
            keep_job_dir=args.keep_job_dir,
        )
    except (VcanRunError, ValueError) as exc:
        _stderr_log(f"error: {exc}")
        return EXIT_RUNNER_ERROR
    if result.message:
        _stderr_log(result.message)
    return result.returncode


if __name__ == "__main__":
    sys.exit(main())
