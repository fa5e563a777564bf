"""Decisions from a posterior: rank probabilities, pairwise probabilities, SUCRA, lineups,
seat racing."""

from ._lineup import SIDES as SIDES
from ._lineup import LineupResult as LineupResult
from ._lineup import format_lineups as format_lineups
from ._lineup import lineup_table as lineup_table
from ._metric import RACE_DISTANCE as RACE_DISTANCE
from ._metric import SIMULATED_METRICS as SIMULATED_METRICS
from ._metric import MetricDraws as MetricDraws
from ._metric import athlete_dri as athlete_dri
from ._metric import metric_draws as metric_draws
from ._metric import metric_names as metric_names
from ._metric import reference_rate as reference_rate
from ._metric import reference_stroke as reference_stroke
from ._metric import seconds_lost as seconds_lost
from ._metric import simulated_metric as simulated_metric
from ._probabilities import BEST_SET_MASS as BEST_SET_MASS
from ._probabilities import Ranking as Ranking
from ._probabilities import mean_mcse as mean_mcse
from ._probabilities import rank_probabilities as rank_probabilities
from ._probabilities import rankability as rankability
from ._rank import UNSURE as UNSURE
from ._rank import RankResult as RankResult
from ._rank import format_ranking as format_ranking
from ._rank import rank_table as rank_table
from ._rank import rankability_reading as rankability_reading
from ._seatrace import SEATRACE_PRIORS as SEATRACE_PRIORS
from ._seatrace import SeatraceFit as SeatraceFit
from ._seatrace import SeatraceResult as SeatraceResult
from ._seatrace import fit_seatrace as fit_seatrace
from ._seatrace import format_seatrace as format_seatrace
from ._seatrace import matrix_method as matrix_method
from ._seatrace import one_swap as one_swap
from ._seatrace import seatrace_data as seatrace_data
from ._seatrace import seatrace_model as seatrace_model
from ._seatrace import seatrace_table as seatrace_table
