"""User-facing errors: the CLI prints them as one line and exits with status 2 (bad input) or 1
(an external tool failed)."""

from __future__ import annotations


class UserError(Exception):
    """Bad input from the user (a file, field or value): one line, exit 2, no traceback."""

    exit_code = 2


class SumoNotFoundError(UserError):
    """SUMO binaries or tools cannot be located."""


class ToolError(RuntimeError):
    """An external tool (SUMO) failed at run time, not because of the input: one line, exit 1."""

    exit_code = 1
