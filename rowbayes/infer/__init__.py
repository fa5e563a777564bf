"""Hierarchical Bayesian inference: model configs, the NumPyro model, runners, posterior files,
diagnostics."""

from ._config import ModelSpec as ModelSpec
from ._config import load_model_spec as load_model_spec
from ._config import parse_model_spec as parse_model_spec
from ._fit import FitResult as FitResult
from ._fit import fit_nuts as fit_nuts
from ._fit import fit_svi as fit_svi
from ._fit import prior_predictive as prior_predictive
from ._fit import simulate_features as simulate_features
from ._model import CohortData as CohortData
from ._model import cohort_data as cohort_data
from ._model import predict_features as predict_features
from ._model import rowing_model as rowing_model
