"""Errors a user can cause, reported as one line and exit status 2."""

import re

__all__ = ["InputError", "UsageError", "DiagnosticsFailed", "EXIT_OK", "EXIT_FAILURE",
           "EXIT_BAD_INPUT", "EXIT_DIAGNOSTICS"]

EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_BAD_INPUT = 2
EXIT_DIAGNOSTICS = 3


# Characters at which str.splitlines() breaks a line: a cell or column name
# holding one (a form feed, U+2028...) must not split the one-line report.
_LINE_BREAKS = re.compile("[\n\r\v\f\x1c\x1d\x1e\x85\u2028\u2029]")


def one_line(text: str) -> str:
    """``text`` with every line-breaking character written as its escape (``\\x0c``)."""
    return _LINE_BREAKS.sub(lambda m: repr(m.group())[1:-1], text)


class InputError(Exception):
    """Bad input from the user: a file, a row, a column and the rule broken.

    The message is the whole report (one line); the CLI prints it and exits 2.

    Parameters
    ----------
    message : str
        What rule was broken.
    file, row, column : optional
        Where. ``row`` is the 1-based data row as a spreadsheet shows it
        (the header is row 1, the first data row is row 2).
    """

    def __init__(self, message: str, *, file=None, row=None, column=None):
        self.file, self.row, self.column, self.rule = file, row, column, message
        where = []
        if file is not None:
            where.append(str(file))
        if row is not None:
            where.append(f"row {row}")
        if column is not None:
            where.append(f"column '{column}'")
        prefix = ", ".join(where)
        super().__init__(one_line(f"{prefix}: {message}" if prefix else message))


class UsageError(InputError):
    """Bad command-line usage (unknown parameter name, bad option value)."""


class DiagnosticsFailed(Exception):
    """Sampling diagnostics failed under ``--strict`` (exit status 3)."""
