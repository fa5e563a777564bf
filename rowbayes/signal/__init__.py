"""Hull IMU signal processing: resampling, calibration, orientation, mount alignment, and the
pipeline from a raw stream to hull-frame surge acceleration, pitch and pitch rate."""

from ..constants import G as G
from ._mount import HullMotion as HullMotion
from ._mount import forward_asymmetry as forward_asymmetry
from ._mount import mount_alignment as mount_alignment
from ._mount import to_hull as to_hull
from ._orientation import Orientation as Orientation
from ._orientation import Tilt as Tilt
from ._orientation import orientation as orientation
from ._orientation import quaternion_to_euler as quaternion_to_euler
from ._orientation import quaternion_to_matrix as quaternion_to_matrix
from ._orientation import tilt_complementary as tilt_complementary
from ._pipeline import HullSignals as HullSignals
from ._pipeline import hull_signals as hull_signals
from ._preprocess import StaticBias as StaticBias
from ._preprocess import block_mean as block_mean
from ._preprocess import clip_outliers as clip_outliers
from ._preprocess import gap_mask as gap_mask
from ._preprocess import resample_uniform as resample_uniform
from ._preprocess import runs as runs
from ._preprocess import saturation_mask as saturation_mask
from ._preprocess import static_bias as static_bias
from ._preprocess import zero_phase_bandpass as zero_phase_bandpass
from ._preprocess import zero_phase_highpass as zero_phase_highpass
from ._preprocess import zero_phase_lowpass as zero_phase_lowpass
