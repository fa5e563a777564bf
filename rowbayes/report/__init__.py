"""Tables, plots and HTML (the only subpackage that imports matplotlib)."""

from ._figures import FIGURES as FIGURES
from ._figures import figure_params as figure_params
from ._figures import make_figures as make_figures
from ._figures import smoothness_sweep as smoothness_sweep
