"""Helpers shared by the file readers: reading bytes, decoding text, CSV rows, numeric cells.

Every helper turns a user mistake into :class:`~rowbayes._errors.InputError`; nothing here
writes files, unpickles or evaluates anything from the file.
"""

from __future__ import annotations

import csv
import io
import re
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

from .._errors import InputError

__all__ = [
    "read_bytes",
    "decode_text",
    "csv_rows",
    "parse_float_cells",
    "snake_case",
    "located_error",
    "brief",
]

# Cells that mean "no value" in numeric columns (compared lower-cased and stripped).
_MISSING = frozenset({"", "nan", "na", "n/a", "null", "none"})


def read_bytes(path: str | Path, limit: int | None = None) -> bytes:
    """The file's bytes (its first ``limit`` bytes if given); a missing/unreadable path is an
    InputError."""
    p = Path(path)
    try:
        if limit is None:
            return p.read_bytes()
        with p.open("rb") as f:
            return f.read(limit)
    except FileNotFoundError:
        raise InputError("file not found", path=p, fix="check the path") from None
    except IsADirectoryError:
        raise InputError("is a directory, not a file", path=p, fix="pass a file") from None
    except OSError as exc:
        raise InputError(f"cannot read file ({exc.strerror or exc})", path=p) from None


def decode_text(raw: bytes, path: str | Path | None, *, kind: str = "CSV") -> str:
    """Decode a text file (UTF-8, optional BOM) and normalise line endings to ``\\n``.

    Raises InputError for empty files and for binary / non-UTF-8 content, so that the caller
    never sees a UnicodeDecodeError.
    """
    if not raw.strip():
        raise InputError("file is empty", path=path, fix=f"pass a {kind} file with data")
    # NUL bytes never occur in text CSV; they do in binary files and UTF-16 exports.
    if b"\x00" in raw:
        raise InputError(
            f"not a text {kind} file (it contains NUL bytes: binary, or UTF-16 encoded?)",
            path=path,
            fix="pass a UTF-8 text file (re-save it as 'CSV UTF-8')",
        )
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(
            f"not a text {kind} file (not valid UTF-8 at byte {exc.start})",
            path=path,
            fix="pass a UTF-8 text file (re-save it as 'CSV UTF-8')",
        ) from None
    # Line numbers in messages must match what an editor shows, for \r\n and lone \r too.
    return text.replace("\r\n", "\n").replace("\r", "\n")


def csv_rows(text: str, delimiter: str, path: str | Path | None) -> Iterator[tuple[int, list[str]]]:
    """Yield ``(line, cells)`` for every row of ``text``; ``line`` is 1-based.

    For a row spanning several lines (quoted newline), ``line`` is its first line.
    Malformed quoting is an InputError naming the line.
    """
    reader = csv.reader(io.StringIO(text), delimiter=delimiter, strict=True)
    last = 0
    while True:
        try:
            row = next(reader)
        except StopIteration:
            return
        except csv.Error as exc:
            raise InputError(f"malformed CSV ({exc})", path=path, row=reader.line_num) from None
        yield last + 1, row
        last = reader.line_num


def fit_width(row: list[str], width: int, path, line: int, fix: str | None = None) -> list[str]:
    """``row`` cut to the header's ``width`` fields, or an InputError naming the line.

    Empty trailing fields (a trailing delimiter) are harmless; any other count shifts columns.
    """
    if len(row) == width:
        return row
    if len(row) > width and all(not c.strip() for c in row[width:]):
        return row[:width]
    raise InputError(
        f"expected {width} fields as in the header, found {len(row)}", path=path, row=line, fix=fix
    )


def brief(exc: BaseException, limit: int = 160) -> str:
    """``"Type: message"`` of a third-party exception for an error line: its first line, and
    when that is longer than ``limit`` characters, cut after the last whole word with "..."."""
    text = (str(exc).strip().splitlines() or [""])[0].strip()
    if len(text) > limit:
        cut = text[:limit].rsplit(" ", 1)[0].rstrip(" ,;:")
        text = f"{cut} ..."
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def located_error(
    problem: str,
    *,
    path: str | Path | None,
    lines: Sequence[int] | np.ndarray | None,
    i: int,
    column: str | None = None,
    fix: str | None = None,
) -> InputError:
    """The InputError of data row ``i`` (0-based).

    Text files have line numbers; binary tables (Parquet) do not, so there the 1-based data
    row index goes into the message instead.
    """
    if lines is None:
        return InputError(f"data row {i + 1}: {problem}", path=path, column=column, fix=fix)
    return InputError(problem, path=path, row=int(lines[i]), column=column, fix=fix)


def parse_float_cells(
    cells: Sequence[str],
    *,
    path: str | Path | None,
    column: str,
    lines: Sequence[int] | np.ndarray | None,
    missing: frozenset[str] = _MISSING,
    allow_missing: bool = True,
    allow_inf: bool = False,
    max_abs: float = 1e15,
) -> np.ndarray:
    """Parse text cells to float64; missing cells become NaN.

    Parameters
    ----------
    cells : sequence of str
        One column of cells, in file order.
    path, column : for messages
        File and column name (as written in the file).
    lines : sequence of int or None
        1-based file line of each cell, or None for binary tables.
    missing : set of str
        Lower-cased, stripped tokens that mean "no value".
    allow_missing : bool
        If False, a missing cell is an InputError.
    allow_inf : bool
        If False, ``inf`` cells are an InputError (they are never a measurement).
    max_abs : float
        Finite values with a larger magnitude are an InputError: no quantity we read gets
        near it, and such values would overflow in unit conversions.

    Returns
    -------
    values : float64 array, shape (len(cells),)
    """
    n = len(cells)
    if n == 0:
        return np.zeros(0)

    def bad(i: int, problem: str, fix: str) -> InputError:
        return located_error(problem, path=path, lines=lines, i=i, column=column, fix=fix)

    arr = np.asarray(cells, dtype=str)
    low = np.char.lower(np.char.strip(arr))
    is_missing = np.isin(low, list(missing))
    if is_missing.any() and not allow_missing:
        raise bad(int(np.argmax(is_missing)), "missing value", "fill in the cell")
    arr = np.where(is_missing, "nan", arr)
    try:
        out = arr.astype(np.float64)
    except ValueError:
        out = np.empty(n)
        for i, c in enumerate(arr):
            try:
                out[i] = float(c)
            except ValueError:
                fix = "fix or remove the cell (leave it empty for a missing value)"
                raise bad(i, f"non-numeric value {str(c)[:40]!r}", fix) from None
    # 'nan' typed into a cell is as missing as an empty cell (float() accepts it too).
    if not allow_missing and np.isnan(out).any():
        raise bad(int(np.argmax(np.isnan(out))), "missing value", "fill in the cell")
    if not allow_inf and np.isinf(out).any():
        i = int(np.argmax(np.isinf(out)))
        fix = "replace it by a measured value or leave the cell empty"
        raise bad(i, f"non-finite value {str(arr[i])[:40]!r}", fix)
    big = np.isfinite(out) & (np.abs(out) > max_abs)
    if big.any():
        i = int(np.argmax(big))
        raise bad(i, f"implausibly large value {str(arr[i])[:40]!r}", "fix the cell")
    return out


_CAMEL = re.compile(r"(?<=[a-z0-9])(?=[A-Z])|(?<=[A-Z])(?=[A-Z][a-z])")


def snake_case(name: str) -> str:
    """``'StrokeDriveTime'`` -> ``'stroke_drive_time'``; other characters become ``_``."""
    s = _CAMEL.sub("_", name.strip())
    s = re.sub(r"[^0-9a-zA-Z]+", "_", s).strip("_").lower()
    return s or "field"
