"""The ``sonar-env`` command line: one module per subcommand, dispatched by :mod:`.main`.

Only this package imports :mod:`agents` (the policies), the top layer of the project.
"""

from sonar_env.cli.main import build_parser, main

__all__ = ["build_parser", "main"]
