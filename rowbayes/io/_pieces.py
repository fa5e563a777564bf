"""Seat-racing piece times: one row per boat per piece, validated."""

from __future__ import annotations

import re
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from .._errors import InputError

__all__ = ["Pieces", "read_pieces", "PIECE_COLUMNS", "START_TYPES"]

#: Required columns of a piece-times table, besides the seats ``seat_1`` (bow) … ``seat_N``.
PIECE_COLUMNS = ("piece", "boat", "time_s", "distance_m")
#: Allowed values of the optional ``start`` column.
START_TYPES = ("rolling", "standing")
_SEAT = re.compile(r"^seat_(\d+)$")
_OPTIONAL = ("lane", "start")


@dataclass(frozen=True)
class Pieces:
    """A validated seat-racing matrix, one row per boat per piece, in the file's order.

    Attributes
    ----------
    piece, boat : str [row]: the piece id and the boat (shell) name.
    time_s : float [row]: the boat's time over the piece [s].
    distance_m : float [row]: the piece's length [m] (the same for the boats of a piece).
    crews : tuple of tuples of athlete ids per row, bow first (trailing empty seats of a
        smaller boat are dropped, so a row's crew size is ``len(crews[row])``).
    lane : str [row] or None; start : str [row] or None (rolling / standing).
    athletes : every athlete id, in the order of first appearance.
    pieces : every piece id, in the order of first appearance (the order the pieces were
        rowed, which the one-swap method reads).
    source : the file name, for messages.
    """

    piece: np.ndarray
    boat: np.ndarray
    time_s: np.ndarray
    distance_m: np.ndarray
    crews: tuple[tuple[str, ...], ...]
    lane: np.ndarray | None
    start: np.ndarray | None
    athletes: tuple[str, ...]
    pieces: tuple[str, ...]
    source: str | None = None

    @property
    def rows(self) -> int:
        return len(self.piece)

    @property
    def crew_size(self) -> np.ndarray:
        """Seats per row [row]."""
        return np.array([len(c) for c in self.crews])

    @property
    def speed(self) -> np.ndarray:
        """Each boat's mean speed over its piece [m/s]."""
        return self.distance_m / self.time_s


def _read_table(path: Path) -> pd.DataFrame:
    if not path.is_file():
        raise InputError("piece-times table not found", path=path)
    try:
        if path.suffix.lower() in (".parquet", ".pq"):
            table = pd.read_parquet(path)
            return table.astype(object).where(table.notna(), "").astype(str)
        return pd.read_csv(path, dtype=str, keep_default_na=False)
    except (ValueError, OSError, UnicodeDecodeError, pd.errors.ParserError) as exc:
        raise InputError(
            f"not a readable table ({type(exc).__name__})",
            path=path,
            fix="give a CSV or Parquet file with one row per boat per piece",
        ) from None


def read_pieces(path: str | Path, squad=None, squad_source: str | None = None) -> Pieces:
    """Read and validate a piece-times table (CSV or Parquet).

    Columns: ``piece, boat, time_s`` [s], ``distance_m`` [m], ``seat_1`` (bow) … ``seat_N``
    (athlete ids), optional ``lane`` and ``start`` (rolling / standing). Other columns are
    ignored, with one note on stderr.

    Parameters
    ----------
    squad : the known athlete ids (e.g. a sides file's), or None: then any id is accepted.
    squad_source : the file that names the squad, for the message about an unknown athlete.

    Raises :class:`~rowbayes._errors.InputError` (one line naming the file, the data row and
    the column) for a missing column, a time or distance that is not a positive number, an
    empty seat before a filled one, an athlete in two boats of one piece, boats of one piece
    with different distances or crew sizes, a piece with one boat (nothing to compare), a
    boat named twice in a piece, and an athlete the squad does not list.
    """
    path = Path(path)
    table = _read_table(path)
    table.columns = [str(c).strip() for c in table.columns]
    seats = sorted((int(m.group(1)), c) for c in table.columns if (m := _SEAT.match(c)) is not None)
    missing = [c for c in PIECE_COLUMNS if c not in table.columns]
    if not seats:
        missing.append("seat_1")
    if missing:
        raise InputError(
            f"no column {missing[0]}",
            path=path,
            column=missing[0],
            fix="give columns piece, boat, time_s, distance_m, seat_1 (bow) ... seat_N",
        )
    numbers = [k for k, _ in seats]
    if numbers != list(range(1, len(seats) + 1)):
        gap = next(k for k in range(1, len(seats) + 2) if k not in numbers)
        raise InputError(
            f"seat columns skip seat_{gap}", path=path, column=f"seat_{gap}", fix="number them 1..N"
        )
    seat_cols = [c for _, c in seats]
    known = {*PIECE_COLUMNS, *_OPTIONAL, *seat_cols}
    ignored = [c for c in table.columns if c not in known]
    if ignored:
        print(
            f"{path}: note: ignoring column(s) {', '.join(ignored)}",
            file=sys.stderr,
        )
    if len(table) == 0:
        raise InputError("the table has no rows", path=path, fix="give one row per boat per piece")
    table = table.map(lambda s: str(s).strip())

    def positive(col: str) -> np.ndarray:
        x = pd.to_numeric(table[col], errors="coerce").to_numpy(float)
        bad = ~(np.isfinite(x) & (x > 0))
        if bad.any():
            i = int(np.argmax(bad))
            what = "not a number" if not np.isfinite(x[i]) else "not positive"
            raise InputError(
                f"data row {i + 1}: {table[col].iloc[i]!r} is {what}",
                path=path,
                column=col,
                fix=f"give the {'time in seconds' if col == 'time_s' else 'length in metres'}",
            )
        return x

    time_s = positive("time_s")
    distance = positive("distance_m")
    for col in ("piece", "boat"):
        empty = (table[col] == "").to_numpy()
        if empty.any():
            raise InputError(f"data row {int(np.argmax(empty)) + 1}: empty", path=path, column=col)
    crews = []
    cells = table[seat_cols].to_numpy(str)
    for i, row in enumerate(cells):
        filled = np.flatnonzero(row != "")
        if filled.size == 0:
            raise InputError(f"data row {i + 1}: no athlete", path=path, column="seat_1")
        size = int(filled[-1]) + 1
        if filled.size != size:
            gap = int(np.flatnonzero(row[:size] == "")[0])
            raise InputError(
                f"data row {i + 1}: seat left empty",
                path=path,
                column=seat_cols[gap],
                fix="give every seat's athlete id (seat_1 = bow)",
            )
        crew = tuple(row[:size])
        twice = [a for a in crew if crew.count(a) > 1]
        if twice:
            raise InputError(
                f"data row {i + 1}: athlete {twice[0]} sits in two seats",
                path=path,
                column=seat_cols[crew.index(twice[0], crew.index(twice[0]) + 1)],
            )
        crews.append(crew)

    start = None
    if "start" in table.columns:
        start = table["start"].str.lower().to_numpy(object)
        bad = ~np.isin(start, [*START_TYPES, ""])
        if bad.any():
            i = int(np.argmax(bad))
            raise InputError(
                f"data row {i + 1}: {table['start'].iloc[i]!r} is not rolling or standing",
                path=path,
                column="start",
            )
    lane = table["lane"].to_numpy(object) if "lane" in table.columns else None

    piece = table["piece"].to_numpy(object)
    boat = table["boat"].to_numpy(object)
    _check_pieces(path, piece, boat, distance, crews, seat_cols)
    athletes = tuple(dict.fromkeys(a for crew in crews for a in crew))
    if squad is not None:
        squad = set(squad)
        for i, crew in enumerate(crews):
            for k, a in enumerate(crew):
                if a not in squad:
                    raise InputError(
                        f"data row {i + 1}: athlete {a} is not in {squad_source or 'the squad'}",
                        path=path,
                        column=seat_cols[k],
                        fix="correct the id or add the athlete there",
                    )
    return Pieces(
        piece=piece,
        boat=boat,
        time_s=time_s,
        distance_m=distance,
        crews=tuple(crews),
        lane=lane,
        start=start,
        athletes=athletes,
        pieces=tuple(dict.fromkeys(piece)),
        source=str(path),
    )


def _check_pieces(path, piece, boat, distance, crews, seat_cols) -> None:
    rows: dict[str, list[int]] = {}
    for i, p in enumerate(piece):
        rows.setdefault(p, []).append(i)
    for p, idx in rows.items():
        first = idx[0]
        if len(idx) < 2:
            raise InputError(
                f"data row {first + 1}: piece {p} has only one boat (nothing to compare)",
                path=path,
                column="piece",
                fix="give every boat of the piece, or drop it",
            )
        seen_boat: dict[str, int] = {}
        seen: dict[str, int] = {}
        for i in idx:
            if boat[i] in seen_boat:
                raise InputError(
                    f"data row {i + 1}: boat {boat[i]} is listed twice in piece {p} "
                    f"(also data row {seen_boat[boat[i]] + 1})",
                    path=path,
                    column="boat",
                )
            seen_boat[boat[i]] = i
            if distance[i] != distance[first]:
                raise InputError(
                    f"data row {i + 1}: piece {p} is {distance[i]:g} m here but "
                    f"{distance[first]:g} m in data row {first + 1}",
                    path=path,
                    column="distance_m",
                    fix="the boats of one piece row the same distance",
                )
            if len(crews[i]) != len(crews[first]):
                small, large = sorted((i, first), key=lambda j: len(crews[j]))
                raise InputError(
                    f"data row {i + 1}: piece {p} has boats of {len(crews[i])} and "
                    f"{len(crews[first])} seats (data row {first + 1}); data row {small + 1} "
                    f"leaves {seat_cols[len(crews[small])]} empty",
                    path=path,
                    column=seat_cols[len(crews[small])],
                    fix="race boats of one size in a piece and fill every seat",
                )
            for k, a in enumerate(crews[i]):
                if a in seen:
                    raise InputError(
                        f"data row {i + 1}: athlete {a} is in two boats of piece {p} "
                        f"(also data row {seen[a] + 1})",
                        path=path,
                        column=seat_cols[k],
                    )
                seen[a] = i
