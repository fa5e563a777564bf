"""Local identifiability per sensor set (placeholder on the branch: being written)."""

SENSOR_SETS: dict[str, tuple[str, ...]] = {}


def identifiability_study(spec, table, folder, *, progress=True, sensors=None, seed=0):
    raise NotImplementedError
