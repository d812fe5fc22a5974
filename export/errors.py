"""The export's error (light: the command line raises it before torch is imported)."""
from __future__ import annotations

from common.cli import UserError


class ExportError(UserError, ValueError):
    """A problem with the export's input; the message is one line that names it."""
