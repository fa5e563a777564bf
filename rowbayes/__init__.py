"""rowbayes: rowing hull IMU pipeline, boat simulator and hierarchical Bayesian models.

The subpackages follow the data flow: :mod:`rowbayes.io` (files) → :mod:`rowbayes.signal` →
:mod:`rowbayes.strokes` → :mod:`rowbayes.features` ↔ :mod:`rowbayes.sim` → :mod:`rowbayes.infer`
→ :mod:`rowbayes.report`; :mod:`rowbayes.pipeline` runs a file through to a features table.
"""

from ._errors import InputError as InputError

__all__ = ["InputError"]
