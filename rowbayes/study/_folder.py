"""The output folder of a design study: its settings, finished work, tables and summary.

A study writes ``DIR/manifest.json`` (the settings that determine its results) first, each
finished unit of work (a chunk of replicates, a sensor set's protocols) to ``DIR/parts/`` as
soon as it is done, and its tables, plots, ``summary.md`` and ``summary.json`` last. Run again
with the same settings, it reuses the finished parts: an interrupted study resumes without
redoing them.
Every file is written atomically (a temporary file renamed into place).
"""

from __future__ import annotations

import json
import math
import os
import shutil
from pathlib import Path

import numpy as np
import pandas as pd

from .._atomic import atomic_write, check_folder, write_table
from .._errors import InputError

__all__ = ["StudyFolder", "rounded"]

#: Significant digits of the numbers in ``summary.json``: results only, the same file from
#: every backend and machine (sums in another order differ in the last bits).
SUMMARY_DIGITS = 4


def rounded(x, digits: int = SUMMARY_DIGITS):
    """``x`` (nested dicts, lists, numbers) with floats to ``digits`` significant digits and
    NumPy scalars as Python ones; non-finite floats as None (JSON has no NaN)."""
    if isinstance(x, dict):
        return {str(k): rounded(v, digits) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [rounded(v, digits) for v in x]
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        x = float(x)
        if not math.isfinite(x):
            return None
        return float(f"{x:.{digits}g}")
    return x


class StudyFolder:
    """``DIR`` of one study (see the module docstring).

    ``settings`` (JSON-able) identify the study. A folder holding the same study is resumed;
    one holding another study is refused unless ``force`` (or unless it has no finished work
    yet), which empties it first; a non-empty folder that holds no study is never emptied.
    """

    def __init__(self, path: str | Path, kind: str, settings: dict, force: bool = False):
        self.path = Path(path)
        self.manifest = {"study": kind, "settings": rounded(settings, 12)}
        self.created = False  # whether this run made the folder (see discard_if_unfinished)
        if os.path.lexists(self.path) and not self.path.is_dir():
            raise InputError(
                "--out is not a folder; it is never replaced",
                path=self.path,
                fix="give a folder name",
            )
        if self.path.is_dir() and any(self.path.iterdir()):
            stored = self._stored()
            if not isinstance(stored, dict) or "study" not in stored:
                raise InputError(
                    "output folder is not empty and holds no rowbayes study; it is never emptied",
                    path=self.path,
                    fix="choose a new or an empty folder",
                )
            if stored != self.manifest:
                if not (force or self._unfinished()):
                    raise InputError(
                        "output folder holds another study (other settings)",
                        path=self.path,
                        fix="pass --force to replace it, or choose another --out",
                    )
                self._empty()
        elif not self.path.exists():
            check_folder(self.path.parent if str(self.path.parent) else Path("."))
            self.path.mkdir()
            self.created = True
        check_folder(self.path)
        self.parts = self.path / "parts"
        self.parts.mkdir(exist_ok=True)
        self.write_json("manifest.json", self.manifest, digits=12)

    def discard_if_unfinished(self) -> None:
        """Remove the folder this run made if the study stopped before any work (a bad
        option found by the study itself): an error leaves no output behind."""
        if self.created and self.path.is_dir() and self._unfinished():
            shutil.rmtree(self.path)

    def _unfinished(self) -> bool:
        """Only a manifest and an empty ``parts/``: a study that stopped before any work."""
        names = {p.name for p in self.path.iterdir()}
        parts = self.path / "parts"
        return names <= {"manifest.json", "parts"} and not (parts.is_dir() and any(parts.iterdir()))

    def _stored(self):
        try:
            return json.loads((self.path / "manifest.json").read_text())
        except (OSError, ValueError):
            return None

    def _empty(self) -> None:
        for p in self.path.iterdir():
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
            else:
                p.unlink()

    # finished work -------------------------------------------------------------------------
    def part(self, key: str) -> Path:
        return self.parts / f"{key}.parquet"

    def has_part(self, key: str) -> bool:
        return self.part(key).is_file()

    def write_part(self, key: str, frame: pd.DataFrame) -> None:
        write_table(frame, self.part(key), force=True)

    def read_part(self, key: str) -> pd.DataFrame:
        return pd.read_parquet(self.part(key))

    # results -------------------------------------------------------------------------------
    def write_table(self, name: str, frame: pd.DataFrame) -> Path:
        return write_table(frame, self.path / name, force=True)

    def write_json(self, name: str, obj, digits: int = SUMMARY_DIGITS) -> Path:
        text = json.dumps(rounded(obj, digits), indent=2, sort_keys=True) + "\n"
        return atomic_write(self.path / name, lambda p: p.write_text(text), force=True)

    def write_figure(self, name: str, fig) -> Path:
        """A matplotlib figure as the PNG ``name`` (written atomically, then closed)."""
        from ..report import save_figure

        save_figure(fig, self.path / name)
        return self.path / name

    def write_text(self, name: str, text: str) -> Path:
        return atomic_write(self.path / name, lambda p: p.write_text(text), force=True)
