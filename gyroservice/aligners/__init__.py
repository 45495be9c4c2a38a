"""aligners"""

from . import sway  # noqa: F401  (registers method "sway"; base.methods() lists the static ones)
