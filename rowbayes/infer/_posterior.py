"""Posterior files: fitted draws, sample stats, data and provenance in one ``xarray.DataTree``.

Layout (ArviZ 1.x conventions, so every ``arviz_stats`` / ``arviz_plots`` function reads it):

* ``posterior``: every sampled / deterministic site, dims ``(chain, draw, ...)``; per-athlete
  variables carry the ``athlete`` dimension with the athlete ids as coordinate values.
* ``sample_stats`` (MCMC): ``diverging``, ``energy``, ``n_steps``, ``tree_depth``,
  ``reached_max_tree_depth``, ...
* ``observed_data``: the observations ``[stroke, feature]`` with NaN in masked cells, and the
  non-index coordinate ``stroke_athlete`` (the athlete id of each stroke).
* ``posterior_predictive``: replicated observations ``[chain, draw, stroke, feature]``.
* ``log_likelihood``: pointwise log-likelihood ``[chain, draw, stroke, feature]`` with NaN in
  masked cells (sum over ``feature`` with ``skipna`` for a per-stroke log-likelihood before LOO).

Root attributes: ``rowbayes_version``, ``model_name``, ``method`` (nuts/svi/least_squares),
``config`` (JSON text: NetCDF attributes cannot hold dicts; read it back with
:func:`read_config`), ``created`` (ISO 8601, UTC), ``num_chains``, ``num_draws``, plus the
caller's ``extra_attrs``.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import importlib.metadata
import json
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import xarray as xr

from .._atomic import atomic_write

__all__ = [
    "to_datatree_from_samples",
    "save_datatree",
    "load_datatree",
    "read_config",
]

SAMPLE_DIMS = ("chain", "draw")
_RESERVED_ATTRS = (
    "rowbayes_version",
    "model_name",
    "method",
    "config",
    "created",
    "num_chains",
    "num_draws",
)


# --------------------------------------------------------------------------------------------
# building


def to_datatree_from_samples(
    samples: Mapping,
    *,
    athlete_ids: Sequence[str],
    feature_names: Sequence[str],
    obs,
    obs_mask=None,
    stroke_athlete,
    method: str = "svi",
    sample_stats: Mapping | None = None,
    posterior_predictive: Mapping | None = None,
    log_likelihood=None,
    model=None,
    model_args: tuple = (),
    model_kwargs: Mapping | None = None,
    config: Mapping | None = None,
    model_name: str,
    dims: Mapping[str, Sequence[str]] | None = None,
    extra_attrs: Mapping | None = None,
    obs_name: str = "obs",
) -> xr.DataTree:
    """Build a posterior ``DataTree`` from draws grouped by chain.

    For NUTS draws (``[chain, draw, ...]``), SVI (draws from the guide: ``[1, draw, ...]``) or
    least squares (bootstrap replicates, ``[1, replicate, ...]``). The root attribute
    ``method`` records which.

    Parameters
    ----------
    samples : dict name -> array [chain, draw, ...]
    athlete_ids, feature_names : coordinate values of the ``athlete`` and ``feature`` dims.
    obs : array [stroke, feature]
        Observations; values in masked cells are ignored (stored as NaN).
    obs_mask : bool array [stroke, feature], optional
        True where observed. Default: where ``obs`` is finite.
    stroke_athlete : array [stroke]
        Athlete of each stroke: ids (strings) or integer indices into ``athlete_ids``.
    method : "nuts" | "svi" | "least_squares" (or another label)
    sample_stats : dict name -> array, optional
        Arrays ``[chain, draw]`` (e.g. ``diverging``, ``energy``) get the sample dims; any other
        array (e.g. an SVI loss trace ``[step]``) is stored with its own dims
        (``elbo_loss`` / ``loss`` get ``svi_step``).
    posterior_predictive : dict name -> array [chain, draw, stroke, feature], optional
    log_likelihood : array [chain, draw, stroke, feature] or dict name -> array, optional
        An array is stored under ``obs_name``; masked cells are set to NaN. When ``None`` and
        ``model`` is given it is computed with
        ``numpyro.infer.log_likelihood(model, samples, *model_args, **model_kwargs)``;
        when ``None`` without a model (or ``False``) there is no ``log_likelihood`` group.
    model, model_args, model_kwargs : the NumPyro model and the arguments it was fitted with,
        optional: used to compute the log-likelihood and to infer dims from plates.
    config : dict
        The run configuration; stored as a JSON string in the ``config`` attribute.
    model_name : str
    dims : dict variable -> list of dim names, e.g. ``{"alpha": ["athlete"]}``
        Overrides / extends the plate-inferred dims. ``obs_name`` defaults to
        ``["stroke", "feature"]``.
    extra_attrs : dict, optional
        More root attributes (values made NetCDF-safe: bools -> int, dicts -> JSON).
    obs_name : str
        Name of the observed site (and of its log-likelihood / predictive variable).
    """
    import arviz_base

    data = _Data.make(athlete_ids, feature_names, obs, obs_mask, stroke_athlete)
    samples = {k: np.asarray(v) for k, v in samples.items()}
    if not samples:
        raise ValueError("no samples given")
    for k, v in samples.items():
        if v.ndim < 2:
            raise ValueError(f"sample {k!r} has shape {v.shape}; expected [chain, draw, ...]")
    num_chains, num_draws = next(iter(samples.values())).shape[:2]
    for k, v in samples.items():
        if v.shape[:2] != (num_chains, num_draws):
            raise ValueError(
                f"sample {k!r} has shape {v.shape}; expected [{num_chains}, {num_draws}, ...]"
            )
    inferred = {}
    if model is not None:
        from arviz_base.io_numpyro import infer_dims

        inferred = infer_dims(model, tuple(model_args), dict(model_kwargs or {}))
    all_dims = _merge_dims(inferred, obs_name, dims)

    groups = {
        "posterior": arviz_base.dict_to_dataset(
            samples,
            inference_library=_numpyro_module(),
            coords=data.coords,
            dims=all_dims,
            sample_dims=list(SAMPLE_DIMS),
        )
    }
    if sample_stats:
        groups["sample_stats"] = _sample_stats_dataset(sample_stats, num_chains, num_draws)
    if log_likelihood is None and model is not None:
        import numpyro

        flat = {k: v.reshape(num_chains * num_draws, *v.shape[2:]) for k, v in samples.items()}
        lls = numpyro.infer.log_likelihood(model, flat, *model_args, **dict(model_kwargs or {}))
        log_likelihood = {
            k: np.asarray(v).reshape(num_chains, num_draws, *np.shape(v)[1:])
            for k, v in lls.items()
        }
    if log_likelihood is not None and log_likelihood is not False:
        ll = _draws_dataset(_as_named(log_likelihood, obs_name), data, all_dims, "log_likelihood")
        groups["log_likelihood"] = _mask_cells(ll, data)
    return _assemble(
        groups,
        data,
        obs_name=obs_name,
        posterior_predictive=posterior_predictive,
        dims=all_dims,
        method=method,
        config=config,
        model_name=model_name,
        extra_attrs=extra_attrs,
    )


def read_config(dt: xr.DataTree) -> dict:
    """The run configuration stored in a posterior ``DataTree`` (its JSON ``config`` attr)."""
    text = dt.attrs.get("config")
    return {} if text in (None, "") else json.loads(text)


# --------------------------------------------------------------------------------------------
# file I/O


def save_datatree(dt: xr.DataTree, path: str | Path, force: bool = False) -> Path:
    """Write ``dt`` to a NetCDF-4 file (h5netcdf engine), atomically.

    The tree is written to a temporary file beside ``path`` and renamed into place, so an
    error leaves neither a partial file nor a changed old one behind.

    Raises
    ------
    rowbayes._errors.InputError
        If ``path`` exists and ``force`` is false, or its folder does not exist.
    """
    _require_h5py()
    return atomic_write(path, lambda tmp: dt.to_netcdf(tmp, engine="h5netcdf"), force)


def load_datatree(path: str | Path) -> xr.DataTree:
    """Read a posterior file written by :func:`save_datatree`, fully into memory.

    The file is closed before returning (it can be overwritten or deleted afterwards).
    Numeric root attributes come back as Python ``int`` / ``float``.
    """
    from .._errors import InputError

    path = Path(path)
    if not path.exists():
        raise InputError("file not found", path=path)
    _require_h5py()
    with xr.open_datatree(path, engine="h5netcdf") as dt:
        loaded = dt.load()
    for node in loaded.subtree:
        node.attrs = {k: _python_attr(v) for k, v in node.attrs.items()}
    return loaded


def _require_h5py() -> None:
    try:
        import h5py  # noqa: F401
    except ImportError as err:  # h5netcdf >= 1.8 makes h5py an optional extra
        raise ImportError(
            "writing posterior files needs h5py: pip install 'h5netcdf[h5py]'"
        ) from err


def _python_attr(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value


# --------------------------------------------------------------------------------------------
# internals


@dataclasses.dataclass(frozen=True)
class _Data:
    athlete_ids: np.ndarray  # str [athlete]
    feature_names: np.ndarray  # str [feature]
    obs: np.ndarray  # float [stroke, feature], NaN where masked
    mask: np.ndarray  # bool [stroke, feature]
    stroke_athlete: np.ndarray  # str [stroke]

    @classmethod
    def make(cls, athlete_ids, feature_names, obs, obs_mask, stroke_athlete) -> _Data:
        ids = np.asarray([str(a) for a in athlete_ids], dtype=str)
        names = np.asarray([str(f) for f in feature_names], dtype=str)
        if len(set(ids.tolist())) != ids.size:
            raise ValueError("athlete_ids are not unique")
        if len(set(names.tolist())) != names.size:
            raise ValueError("feature_names are not unique")
        obs = np.asarray(obs, dtype=float)
        if obs.ndim != 2 or obs.shape[1] != names.size:
            raise ValueError(f"obs has shape {obs.shape}; expected [stroke, {names.size}]")
        mask = np.isfinite(obs) if obs_mask is None else np.asarray(obs_mask)
        if mask.shape != obs.shape or mask.dtype != bool:
            raise ValueError(f"obs_mask must be a bool array of shape {obs.shape}")
        if not np.isfinite(obs[mask]).all():
            raise ValueError("obs has non-finite values in cells that obs_mask marks observed")
        sa = np.asarray(stroke_athlete)
        if sa.shape != (obs.shape[0],):
            raise ValueError(f"stroke_athlete has shape {sa.shape}; expected ({obs.shape[0]},)")
        if np.issubdtype(sa.dtype, np.integer):
            if sa.size and (sa.min() < 0 or sa.max() >= ids.size):
                raise ValueError("stroke_athlete indices out of range of athlete_ids")
            sa = ids[sa] if sa.size else np.asarray([], dtype=str)
        else:
            sa = np.asarray([str(a) for a in sa], dtype=str)
            unknown = sorted(set(sa.tolist()) - set(ids.tolist()))
            if unknown:
                raise ValueError(f"stroke_athlete has ids not in athlete_ids: {unknown[:5]}")
        return cls(ids, names, np.where(mask, obs, np.nan), mask, sa)

    @property
    def n_strokes(self) -> int:
        return int(self.obs.shape[0])

    @property
    def coords(self) -> dict:
        return {
            "athlete": self.athlete_ids,
            "feature": self.feature_names,
            "stroke": np.arange(self.n_strokes),
        }


def _merge_dims(inferred: Mapping, obs_name: str, dims: Mapping | None) -> dict[str, list[str]]:
    """Plate-inferred dims, then ``obs_name -> [stroke, feature]``, then the caller's dims."""
    merged = {k: list(v) for k, v in inferred.items()}
    merged[obs_name] = ["stroke", "feature"]
    merged.update({k: list(v) for k, v in (dims or {}).items()})
    return merged


def _numpyro_module():
    import numpyro

    return numpyro


def _as_named(arrays, obs_name: str) -> dict:
    if isinstance(arrays, Mapping):
        return {k: np.asarray(v) for k, v in arrays.items()}
    return {obs_name: np.asarray(arrays)}


def _draws_dataset(arrays: dict, data: _Data, dims: Mapping, group: str) -> xr.Dataset:
    """[chain, draw, ...] arrays -> Dataset; [chain, draw, stroke, feature] ones get those dims."""
    import arviz_base

    use_dims = {}
    for k, v in arrays.items():
        if v.ndim < 2:
            raise ValueError(f"{group} {k!r} has shape {v.shape}; expected [chain, draw, ...]")
        if k in dims:
            use_dims[k] = list(dims[k])
        elif v.shape[2:] == data.obs.shape:
            use_dims[k] = ["stroke", "feature"]
        elif v.shape[2:] == (data.n_strokes,):
            use_dims[k] = ["stroke"]
    return arviz_base.dict_to_dataset(
        arrays,
        inference_library=_numpyro_module(),
        coords=data.coords,
        dims=use_dims,
        sample_dims=list(SAMPLE_DIMS),
        skip_event_dims=group == "log_likelihood",
    )


def _mask_cells(ds: xr.Dataset, data: _Data) -> xr.Dataset:
    """NaN in the masked cells of every [stroke, feature] variable."""
    mask = xr.DataArray(data.mask, dims=("stroke", "feature"))
    out = ds.copy()
    for k, da in ds.data_vars.items():
        if "stroke" in da.dims and "feature" in da.dims:
            out[k] = da.where(mask)
    return out


def _sample_stats_dataset(stats: Mapping, num_chains: int, num_draws: int) -> xr.Dataset:
    import arviz_base

    drawn, other = {}, {}
    for k, v in stats.items():
        v = np.asarray(v)
        (drawn if v.shape[:2] == (num_chains, num_draws) else other)[k] = v
    ds = arviz_base.dict_to_dataset(
        drawn,
        inference_library=_numpyro_module(),
        sample_dims=list(SAMPLE_DIMS),
    )
    if not drawn:  # keep the sample coordinates even when only e.g. a loss trace is stored
        ds = ds.assign_coords(chain=np.arange(num_chains), draw=np.arange(num_draws))
    for k, v in other.items():
        if k in ("elbo_loss", "loss") and v.ndim == 1:
            dnames = ("svi_step",)
        else:
            dnames = tuple(f"{k}_dim_{i}" for i in range(v.ndim))
        ds[k] = xr.DataArray(v, dims=dnames)
    return ds


def _with_stroke_athlete(ds: xr.Dataset, data: _Data) -> xr.Dataset:
    if "stroke" in ds.dims:
        ds = ds.assign_coords(stroke_athlete=("stroke", data.stroke_athlete))
    return ds


def _assemble(
    groups: dict,
    data: _Data,
    *,
    obs_name: str,
    posterior_predictive: Mapping | None,
    dims: Mapping,
    method: str,
    config: Mapping | None,
    model_name: str,
    extra_attrs: Mapping | None,
) -> xr.DataTree:
    import arviz_base

    if posterior_predictive:
        groups["posterior_predictive"] = _draws_dataset(
            _as_named(posterior_predictive, obs_name), data, dims, "posterior_predictive"
        )
    observed = arviz_base.dict_to_dataset(
        {obs_name: data.obs},
        inference_library=_numpyro_module(),
        coords=data.coords,
        dims={obs_name: ["stroke", "feature"]},
        sample_dims=[],
    )
    groups["observed_data"] = observed
    groups = {name: _with_stroke_athlete(ds, data) for name, ds in groups.items()}
    order = ["posterior", "sample_stats", "log_likelihood", "posterior_predictive"]
    order += ["observed_data"]
    order += [g for g in groups if g not in order]
    dt = xr.DataTree.from_dict({g: groups[g] for g in order if g in groups})

    post = groups["posterior"]
    attrs = {
        "rowbayes_version": _rowbayes_version(),
        "model_name": str(model_name),
        "method": str(method),
        "config": json.dumps(dict(config or {}), sort_keys=True, default=_json_default),
        "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "num_chains": int(post.sizes.get("chain", 0)),
        "num_draws": int(post.sizes.get("draw", 0)),
    }
    for k, v in (extra_attrs or {}).items():
        if k in _RESERVED_ATTRS:
            raise ValueError(f"extra_attrs may not set the reserved attribute {k!r}")
        attrs[str(k)] = _netcdf_attr(v)
    dt.attrs = attrs
    return dt


def _rowbayes_version() -> str:
    try:
        return importlib.metadata.version("rowbayes")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def _json_default(obj):
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, set | frozenset):
        return sorted(obj, key=str)
    if isinstance(obj, _dt.datetime | _dt.date):
        return obj.isoformat()
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return dataclasses.asdict(obj)
    return str(obj)


def _netcdf_attr(value):
    """A value NetCDF can store as an attribute: str, int, float or a list of one of them."""
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, bool):
        return int(value)
    if isinstance(value, int | float | str):
        return value
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, _dt.datetime | _dt.date):
        return value.isoformat()
    if isinstance(value, list | tuple | np.ndarray) and len(value) > 0:
        items = [v.item() if isinstance(v, np.generic) else v for v in value]
        if all(isinstance(v, str) for v in items):
            return items
        if all(isinstance(v, int | float) and not isinstance(v, bool) for v in items):
            return items
    return json.dumps(value, sort_keys=True, default=_json_default)
