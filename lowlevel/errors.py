"""The one exception type for a user's mistake (bad file, bad argument): the CLI prints it, no traceback.

It lives in the bottom layer so every layer can raise it; library code raises it, never prints.
"""

from __future__ import annotations


class UserError(Exception):
    """An error in something the user gave us; the message alone must tell them what to fix."""
