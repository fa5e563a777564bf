"""Errors that mean "the user gave us something we cannot use".

The CLI turns these into a one-line message and exit code 2, without a traceback.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["InputError"]


class InputError(ValueError):
    """Bad user input: a file, a column, a row or a parameter we cannot use.

    The message is one line: where the problem is, what it is, and what to do.

    Parameters
    ----------
    problem : str
        What is wrong, e.g. ``"non-numeric value 'abc'"``.
    path : str or Path, optional
        The file the problem is in.
    row : int, optional
        1-based line number in the file (as a text editor shows it).
    column : str, optional
        Column (or parameter / key) name.
    fix : str, optional
        What the user can do about it.
    """

    def __init__(
        self,
        problem: str,
        *,
        path: str | Path | None = None,
        row: int | None = None,
        column: str | None = None,
        fix: str | None = None,
    ):
        self.problem = problem
        self.path = None if path is None else str(path)
        self.row = row
        self.column = column
        self.fix = fix
        where = []
        if self.path is not None:
            where.append(self.path)
        if row is not None:
            where.append(f"row {row}")
        if column is not None:
            where.append(f"column '{column}'")
        msg = ", ".join(where)
        msg = f"{msg}: {problem}" if msg else problem
        if fix:
            msg = f"{msg}; {fix}"
        super().__init__(msg.replace("\n", " "))
