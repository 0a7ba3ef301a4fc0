"""The ``whsim`` command line: one module per command (Typer).

See :mod:`whsim.cli.main` for the commands and global flags.
"""

from whsim.cli.main import app, main

__all__ = ["app", "main"]
