"""Studies on the model rather than on data: identifiability, simulation-based calibration,
protocol design, error budget, coverage on cohorts with known truth."""

from ._budget import NUISANCES as NUISANCES
from ._budget import simulator_budget as simulator_budget
from ._cohort import draw_cohort as draw_cohort
from ._cohort import simulated_cohort as simulated_cohort
from ._coverage import FLAGGED as FLAGGED
from ._coverage import truth_coverage as truth_coverage
from ._executor import BACKENDS as BACKENDS
from ._executor import run_tasks as run_tasks
from ._folder import StudyFolder as StudyFolder
from ._identify import SENSOR_SETS as SENSOR_SETS
from ._identify import identifiability_study as identifiability_study
from ._local import LocalModel as LocalModel
from ._local import design_information as design_information
from ._local import feature_fisher as feature_fisher
from ._local import fisher as fisher
from ._local import local_model as local_model
from ._local import posterior_cov as posterior_cov
from ._protocol import protocol_study as protocol_study
from ._sbc import LEVELS as LEVELS
from ._sbc import SBCResult as SBCResult
from ._sbc import binomial_range as binomial_range
from ._sbc import design_table as design_table
from ._sbc import interval_coverage as interval_coverage
from ._sbc import pit_uniformity as pit_uniformity
from ._sbc import rank_uniformity as rank_uniformity
from ._sbc import sbc as sbc
from ._sbc import sbc_chunk as sbc_chunk
from ._sbc import sbc_study as sbc_study
from ._through import TRANSIENT_S as TRANSIENT_S
from ._through import PipelineReplicates as PipelineReplicates
from ._through import session_key as session_key
