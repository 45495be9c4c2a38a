"""The ``gyroservice`` command line: one module per command, each with ``register(sub)``
adding its subparser and a ``cmd_*`` function taking the parsed arguments and returning
the exit status; :mod:`.main` builds the tree. Nothing in the package imports this.

``simulate``, ``align``, ``drivers``, ``bench``, ``run``, ``check-config``, ``replay``,
``status``, ``characterize``, ``install-systemd``; shared helpers in :mod:`._common`.
"""

from __future__ import annotations

from .main import main

__all__ = ["main"]
