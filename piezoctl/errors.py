"""Typed exceptions of piezoctl.

Every error caused by the user's input (an expression, a spec, a data file, a command-line
argument) derives from :class:`InputError`; the command line turns it into a one-line message on
stderr and exit code 2. Anything else is a bug and keeps its traceback.
"""

from __future__ import annotations


class PiezoctlError(Exception):
    """Base class of all piezoctl errors."""


class InputError(PiezoctlError, ValueError):
    """Bad input from the user: the message says what was wrong and where."""


class ExpressionError(InputError):
    """A transfer-function expression that cannot be parsed or represented.

    Attributes
    ----------
    text : str
        The expression.
    position : int or None
        0-based index of the offending character.
    """

    def __init__(self, message: str, text: str = "", position: int | None = None):
        self.text = text
        self.position = position
        self.reason = message
        super().__init__(self._format())

    def _format(self) -> str:
        if self.position is None or not self.text:
            return f"{self.reason} in expression {self.text!r}" if self.text else self.reason
        caret = " " * self.position + "^"
        return (f"{self.reason} at column {self.position + 1} of expression\n"
                f"  {self.text}\n  {caret}")


class SpecError(InputError):
    """An invalid design spec (YAML): the message lists every problem with its key path."""


class DataError(InputError):
    """An unreadable or unusable measurement file: names the file, line or column."""


class UnsupportedError(PiezoctlError, NotImplementedError):
    """A valid request outside what piezoctl can compute with a guarantee."""
