"""rowbayes: rowing hull IMU pipeline, boat simulator and hierarchical Bayesian models.

The subpackages follow the data flow: :mod:`rowbayes.io` (files) → :mod:`rowbayes.signal` →
:mod:`rowbayes.strokes` → :mod:`rowbayes.features` ↔ :mod:`rowbayes.sim` → :mod:`rowbayes.infer`
→ :mod:`rowbayes.report`; :mod:`rowbayes.pipeline` runs a file through to a features table.
:func:`sample_data` finds the sample data and model configs shipped with the package.
"""

from ._errors import InputError as InputError
from ._samples import sample_data as sample_data

__all__ = ["InputError", "sample_data"]
