"""Tables, plots and HTML (the only subpackage that imports matplotlib)."""

from ._design import pit_ecdf_plot as pit_ecdf_plot
from ._design import profile_figure as profile_figure
from ._design import protocol_figure as protocol_figure
from ._design import sd_ratio_figure as sd_ratio_figure
from ._design import z_contraction_figure as z_contraction_figure
from ._figures import FIGURES as FIGURES
from ._figures import figure_params as figure_params
from ._figures import make_figures as make_figures
from ._figures import save_figure as save_figure
from ._figures import smoothness_sweep as smoothness_sweep
from ._html import REPORT_SECTIONS as REPORT_SECTIONS
from ._html import VERDICT_WORDS as VERDICT_WORDS
from ._html import report_html as report_html
from ._lineups import LINEUP_FIGURE as LINEUP_FIGURE
from ._lineups import lineup_bars as lineup_bars
from ._lineups import lineup_figure as lineup_figure
from ._ranks import RANK_FIGURES as RANK_FIGURES
from ._ranks import metric_forest as metric_forest
from ._ranks import pairwise_matrix as pairwise_matrix
from ._ranks import rank_figures as rank_figures
from ._ranks import rank_heatmap as rank_heatmap
