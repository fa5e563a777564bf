"""Stroke segmentation and the StrokeSet container."""

from ._means import MAX_CHANNEL_GAP as MAX_CHANNEL_GAP
from ._means import stroke_means as stroke_means
from ._segment import detect_catches as detect_catches
from ._segment import detect_finishes as detect_finishes
from ._segment import finish_step as finish_step
from ._segment import segment as segment
from ._strokeset import CHANNELS as CHANNELS
from ._strokeset import QUALITY_FLAGS as QUALITY_FLAGS
from ._strokeset import StrokeSet as StrokeSet
from ._strokeset import phase_grid as phase_grid
