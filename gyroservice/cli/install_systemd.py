"""``gyroservice install-systemd``: write the systemd unit, the field config template and the
CAN network and udev examples shipped in the package (``gyroservice/data/install/``) where
systemd, systemd-networkd and udev read them, so that ``pip install gyroservice`` needs no
checkout.

The unit goes to ``etc/systemd/system/``, the directory for units the administrator
installs (``lib/systemd/system`` belongs to the distribution's packages, and ``/usr`` may be
read-only); its ``ExecStart=`` names this installation's console script. Nothing is
overwritten silently: a file that exists with other content is refused (exit 78, nothing
written) unless ``--force``, which keeps the old file as ``NAME.old``.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import sys
import sysconfig
import tempfile
from dataclasses import dataclass
from pathlib import Path

from ..errors import GyroserviceError
from ..resources import data_path
from ._common import EXIT_CONFIG, EXIT_FAIL, EXIT_OK

#: the console script path in the shipped unit, replaced by this installation's
SHIPPED_EXEC = "/usr/local/bin/gyroservice"
#: characters ExecStart= takes literally (no quoting, no % specifier, no $ expansion)
_PLAIN_PATH = re.compile(r"[A-Za-z0-9._/+@-]+")
_EXEC_START = re.compile(r"^ExecStart=(\S+)(?=\s)", re.MULTILINE)
BACKUP_SUFFIX = ".old"


@dataclass(frozen=True)
class Target:
    """One shipped file: its name in ``gyroservice/data/install/``, where it goes (relative
    to the prefix) and what it is."""

    source: str
    dest: str
    what: str


TARGETS = (
    Target("gyroservice.service", "etc/systemd/system/gyroservice.service", "systemd unit"),
    Target("gyroservice.toml", "etc/gyroservice/gyroservice.toml", "config template, to edit"),
    Target("80-can0.network", "etc/systemd/network/80-can0.network", "can0 at 250 kbit/s, systemd-networkd"),
    Target(
        "70-gyroservice-imu.rules",
        "etc/udev/rules.d/70-gyroservice-imu.rules",
        "udev rule for /dev/gyro0, inactive until edited",
    ),
)


class InstallRefused(GyroserviceError):
    """A precondition of the install failed (exit 78); the message says which and what to do."""


def console_script() -> Path:
    """The ``gyroservice`` console script of this installation, resolved: the script being
    run, else the one in this interpreter's scripts directory (a venv's ``bin/``), else the
    first on ``PATH``."""
    candidates = []
    argv0 = Path(sys.argv[0])
    if argv0.name == "gyroservice":
        candidates.append(argv0)
    candidates.append(Path(sysconfig.get_path("scripts")) / "gyroservice")
    on_path = shutil.which("gyroservice")
    if on_path is not None:
        candidates.append(Path(on_path))
    for c in candidates:
        if c.is_file() and os.access(c, os.X_OK):
            return c.resolve()
    raise InstallRefused(
        "cannot find the gyroservice console script (looked at "
        + ", ".join(str(c) for c in candidates)
        + "): install the package with pip so that it has one"
    )


def unit_text(shipped: str, script: Path) -> str:
    """The shipped unit with ``ExecStart=``'s binary replaced by ``script``."""
    if not _PLAIN_PATH.fullmatch(str(script)):
        raise InstallRefused(
            f"the console script's path {str(script)!r} has characters ExecStart= would "
            "interpret (space, quote, %, $): install into a plain path such as /opt/gyroservice"
        )
    found = _EXEC_START.findall(shipped)
    if found != [SHIPPED_EXEC]:  # the shipped unit is ours: a mismatch is a packaging bug
        raise RuntimeError(f"shipped unit: ExecStart= binaries {found}, expected [{SHIPPED_EXEC!r}]")
    return _EXEC_START.sub(lambda _m: f"ExecStart={script}", shipped)


@dataclass(frozen=True)
class Planned:
    """A file to write: where, its bytes, what it is and its state on disk now."""

    path: Path
    content: bytes
    what: str
    state: str  # "new" | "unchanged" | "differs"


def _state(path: Path, content: bytes) -> str:
    if not path.exists():
        return "new"
    return "unchanged" if path.read_bytes() == content else "differs"


def plan(prefix: Path, script: Path, config: bool = True) -> list[Planned]:
    """What :func:`install` would write under ``prefix`` (without the config template if not
    ``config``); reads, writes nothing."""
    out = []
    for t in TARGETS:
        if not config and t.source.endswith(".toml"):
            continue
        text = data_path("install", t.source).read_text(encoding="utf-8")
        if t.source.endswith(".service"):
            text = unit_text(text, script)
        content = text.encode()
        path = prefix / t.dest
        if path.is_dir():
            raise InstallRefused(f"{path} is a directory")
        out.append(Planned(path, content, t.what, _state(path, content)))
    return out


def _write(path: Path, content: bytes, backup: bool) -> None:
    """``content`` to ``path`` (mode 0644) in one rename; the old file to ``NAME.old`` first."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(content)
        os.chmod(tmp, 0o644)
        if backup:
            os.replace(path, path.with_name(path.name + BACKUP_SUFFIX))
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def install(prefix: Path, script: Path, force: bool, config: bool = True) -> list[Planned]:
    """Write every shipped file under ``prefix`` (the config template only if ``config``);
    refuse (writing nothing) if one exists with other content and not ``force``. Returns the
    plan as it was before writing."""
    planned = plan(prefix, script, config)
    differs = [p for p in planned if p.state == "differs"]
    if differs and not force:
        raise InstallRefused(
            "not overwriting, nothing written: "
            + ", ".join(str(p.path) for p in differs)
            + f" {'differs' if len(differs) == 1 else 'differ'} from what this version ships. "
            "Compare with `gyroservice install-systemd --prefix /tmp/new`, then rerun with --force "
            f"(the old files are kept as NAME{BACKUP_SUFFIX}); --no-config leaves your config out"
        )
    for p in planned:
        if p.state != "unchanged":
            _write(p.path, p.content, backup=p.state == "differs")
    return planned


def next_steps(prefix: Path, script: Path) -> list[str]:
    """The commands that come after the files are in place (``script``: the console script,
    by its full path: a venv's is not on root's PATH)."""
    conf = "/etc/gyroservice/gyroservice.toml"
    steps = [
        f"edit {conf}: [site] latitude_deg, [input] driver, url, sensor",
        f"{script} check-config {conf}",
        "systemctl daemon-reload",
        "systemctl enable --now systemd-networkd      # brings up can0 (80-can0.network)",
        "optional, a stable /dev/gyro0: edit /etc/udev/rules.d/70-gyroservice-imu.rules (steps inside)",
        "systemctl enable --now gyroservice",
        "systemctl status gyroservice; journalctl -u gyroservice -f",
    ]
    if prefix.resolve() != Path("/"):
        steps.insert(0, f"copy the tree under {prefix} to / (the paths in the files are for the target root)")
    return steps


def cmd_install_systemd(args: argparse.Namespace) -> int:
    prefix = Path(args.prefix).absolute()
    try:
        script = console_script()
        planned = install(prefix, script, args.force, config=not args.no_config)
    except InstallRefused as exc:
        print(f"gyroservice install-systemd: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    except OSError as exc:
        hint = " (run as root, or pass --prefix DIR)" if isinstance(exc, PermissionError) else ""
        print(f"gyroservice install-systemd: cannot write: {exc}{hint}", file=sys.stderr)
        return EXIT_FAIL
    verb = {"new": "wrote", "differs": "replaced", "unchanged": "unchanged"}
    for p in planned:
        note = f"; old one kept as {p.path.name}{BACKUP_SUFFIX}" if p.state == "differs" else ""
        print(f"{verb[p.state]:9s} {p.path}  ({p.what}{note})")
    print(f"ExecStart= {script}")
    print("next:")
    for step in next_steps(prefix, script):
        print(f"  {step}")
    return EXIT_OK


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``install-systemd`` to the ``gyroservice`` parser."""
    i = sub.add_parser(
        "install-systemd",
        help="write the systemd unit, a config template and the can0/udev examples under --prefix",
        description=(
            "Writes the systemd unit (ExecStart= this installation's console script) to "
            "PREFIX/etc/systemd/system/, the config template to PREFIX/etc/gyroservice/, "
            "80-can0.network to PREFIX/etc/systemd/network/ and a udev rule example to "
            "PREFIX/etc/udev/rules.d/. A file that exists with other content is refused "
            "(exit 78, nothing written) unless --force."
        ),
    )
    i.add_argument("--prefix", default="/", help="root to write under (default /); e.g. a staging dir")
    i.add_argument(
        "--force",
        action="store_true",
        help=f"replace files that differ from the shipped ones (the old ones kept as NAME{BACKUP_SUFFIX})",
    )
    i.add_argument(
        "--no-config",
        action="store_true",
        help="leave etc/gyroservice/gyroservice.toml out (an upgrade of the unit and the examples)",
    )
    i.set_defaults(func=cmd_install_systemd)
