"""Run a command under the seccomp filters the unit asks systemd for (test helper).

    /usr/bin/python3 tests/helpers/seccomp_exec.py --deny SYSCALL,SYSCALL,... -- COMMAND ARGS...

Installs, then execs COMMAND (filters survive execve, as under systemd):

* ``--deny``: each named syscall fails with EPERM, as ``SystemCallFilter=~...`` with
  ``SystemCallErrorNumber=EPERM`` does (names this kernel/libseccomp does not know are
  skipped: systemd skips them too);
* ``MemoryDenyWriteExecute=yes`` the way systemd 252 implements it (src/shared/seccomp-util.c,
  seccomp_memory_deny_write_execute): mmap with PROT_WRITE|PROT_EXEC, mprotect /
  pkey_mprotect adding PROT_EXEC, shmat with SHM_EXEC fail with EPERM.

Needs libseccomp's Python bindings (Debian python3-seccomp), so it runs under the system
python3, not the venv. Written by hand because nothing else here applies a seccomp filter
to a process without systemd as PID 1.
"""

from __future__ import annotations

import contextlib
import errno
import os
import sys

import seccomp

PROT_WRITE, PROT_EXEC = 0x2, 0x4
SHM_EXEC = 0o100000


def build(deny: list[str]) -> seccomp.SyscallFilter:
    f = seccomp.SyscallFilter(defaction=seccomp.ALLOW)
    eperm = seccomp.ERRNO(errno.EPERM)
    for name in deny:
        with contextlib.suppress(RuntimeError, ValueError, OSError):  # not a syscall on this architecture
            f.add_rule(eperm, name)
    wx = PROT_WRITE | PROT_EXEC
    f.add_rule(eperm, "mmap", seccomp.Arg(2, seccomp.MASKED_EQ, wx, wx))
    for name in ("mprotect", "pkey_mprotect"):
        f.add_rule(eperm, name, seccomp.Arg(2, seccomp.MASKED_EQ, PROT_EXEC, PROT_EXEC))
    f.add_rule(eperm, "shmat", seccomp.Arg(2, seccomp.MASKED_EQ, SHM_EXEC, SHM_EXEC))
    return f


def main(argv: list[str]) -> int:
    if "--" not in argv:
        print(__doc__, file=sys.stderr)
        return 2
    opts, cmd = argv[: argv.index("--")], argv[argv.index("--") + 1 :]
    deny: list[str] = []
    if opts[:1] == ["--deny"] and len(opts) == 2:
        deny = [n for n in opts[1].split(",") if n]
    build(deny).load()  # sets no_new_privs, like NoNewPrivileges=yes
    os.execvp(cmd[0], cmd)
    return 127  # pragma: no cover - execvp does not return


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
