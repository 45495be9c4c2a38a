"""Optional dependencies: the ``[analysis]`` extra (bench, plots, Allan characterisation).

The daemon (``run``, ``check-config``, ``replay``, ``simulate``, ``status``) needs none of
them; ``pip install gyroservice`` leaves them out. A command that needs them calls
:func:`require_analysis` first and gets one clear line instead of a traceback.
"""

from __future__ import annotations

from importlib.util import find_spec

from .errors import UserError

ANALYSIS_INSTALL = "pip install 'gyroservice[analysis]'"


def missing(*modules: str) -> list[str]:
    """The top-level modules of ``modules`` that are not installed."""
    return [m for m in modules if find_spec(m.split(".")[0]) is None]


def require_analysis(feature: str, *modules: str) -> None:
    """Raise the CLI's one-line :class:`~gyroservice.errors.UserError` (exit 2) if any of
    ``modules`` is missing, naming them and the extra that provides them."""
    gone = missing(*modules)
    if gone:
        raise UserError(
            f"{feature} needs {', '.join(gone)}, from the analysis extra: {ANALYSIS_INSTALL} "
            "(from a checkout: pip install '.[analysis]')"
        )
