"""The project's exception root and the user-facing errors every floor may raise.

:class:`GyroserviceError` is the root; :class:`UserError` is a problem with the user's
input (one line on stderr, exit 2) and :class:`ProfileError` a sensor profile refused
(exit 78, ``os.EX_CONFIG``). Library code raises these without importing the command line.
"""

from __future__ import annotations

__all__ = ["GyroserviceError", "ProfileError", "UserError"]


class GyroserviceError(Exception):
    """Root of every gyroservice exception."""


class UserError(GyroserviceError):
    """A problem with the user's input: printed as one line, exit 2 (``exit_code``)."""

    exit_code = 2


class ProfileError(UserError):
    """A sensor profile refused (unreadable, a key out of range): exit 78, the key named."""

    exit_code = 78
