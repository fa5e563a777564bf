"""File readers: raw IMU recordings, Quiske and NK SpeedCoach per-stroke exports, FIT files,
seat-racing piece times.

Every reader validates its input and raises :class:`rowbayes.InputError` (one line:
file, row/column, problem, fix) for anything it cannot use; nothing wrong is returned silently,
and what was cleaned is counted on the result. The readers never write files and never unpickle
or evaluate file content.
"""

from ._aux import AUX_ALIASES as AUX_ALIASES
from ._aux import AUX_BOUNDS as AUX_BOUNDS
from ._aux import AUX_COLUMNS as AUX_COLUMNS
from ._aux import MAX_FIX_SPEED as MAX_FIX_SPEED
from ._aux import haversine as haversine
from ._aux import speed_from_fixes as speed_from_fixes
from ._dispatch import FORMATS as FORMATS
from ._dispatch import READER_OPTIONS as READER_OPTIONS
from ._dispatch import read as read
from ._dispatch import sniff_format as sniff_format
from ._fit import read_fit_strokes as read_fit_strokes
from ._imu import CLEANING_KEYS as CLEANING_KEYS
from ._imu import IMU_COLUMNS as IMU_COLUMNS
from ._imu import Recording as Recording
from ._imu import read_imu as read_imu
from ._pieces import PIECE_COLUMNS as PIECE_COLUMNS
from ._pieces import START_TYPES as START_TYPES
from ._pieces import Pieces as Pieces
from ._pieces import read_pieces as read_pieces
from ._quiske import QuiskeStrokes as QuiskeStrokes
from ._quiske import read_quiske as read_quiske
from ._speedcoach import SPEEDCOACH_COLUMNS as SPEEDCOACH_COLUMNS
from ._speedcoach import read_speedcoach as read_speedcoach

__all__ = [
    "AUX_ALIASES",
    "AUX_BOUNDS",
    "AUX_COLUMNS",
    "MAX_FIX_SPEED",
    "FORMATS",
    "READER_OPTIONS",
    "CLEANING_KEYS",
    "IMU_COLUMNS",
    "SPEEDCOACH_COLUMNS",
    "PIECE_COLUMNS",
    "START_TYPES",
    "Pieces",
    "read_pieces",
    "QuiskeStrokes",
    "haversine",
    "Recording",
    "read",
    "read_fit_strokes",
    "read_imu",
    "read_quiske",
    "read_speedcoach",
    "sniff_format",
    "speed_from_fixes",
]
