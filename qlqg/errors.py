"""The command line's shared pieces: its error and its SIGTERM, which every subcommand raises and none imports from the CLI."""
from __future__ import annotations

__all__ = ["CommandError", "Terminated"]


class CommandError(Exception):
    """A user-facing failure of a subcommand: printed as ``qlqg <cmd>: error: ...``, exit 1."""


class Terminated(KeyboardInterrupt):
    """SIGTERM as an exception: ``finally`` blocks run (FMU instances freed, temporary files
    and directories removed) as after Ctrl-C, instead of the process just ending."""
