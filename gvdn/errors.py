"""The one exception type for user mistakes: defined on the lab side (``gvdn_lab.errors``), which imports
nothing of gvdn, and the same class everywhere."""

from gvdn_lab.errors import GvdnError, one_line

__all__ = ["GvdnError", "one_line"]
