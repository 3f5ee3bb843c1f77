"""The project's typed errors: a base class the command line reports as one line.

A module that raises an error of its own (a board that does not answer, a recording with
a bad header) subclasses :class:`SonarEnvError`; ``sonar-env`` then prints
``sonar-env: error: <message>`` and exits with status 2 instead of a traceback, as it does
for ``ValueError`` and ``OSError``.
"""

from __future__ import annotations


class SonarEnvError(Exception):
    """Base class of the errors sonar-env raises on bad input or a failing device.

    The message is what the user reads: say what was wrong and how to fix it, in a line.
    """
