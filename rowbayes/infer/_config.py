"""Model configs: ``models/*.toml`` -> a validated, typed :class:`ModelSpec`."""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType

from .._errors import InputError
from ..features import FEATURES
from ..sim import PRESETS, preset

__all__ = [
    "ModelSpec",
    "ParamSpec",
    "Normal",
    "Discrepancy",
    "load_model_spec",
    "parse_model_spec",
    "spec_from_config",
    "PARAMETERS",
]

#: Parameters a model may infer: the transforms their priors may be written on (the first is
#: the default; ``transform = "..."`` in a config picks another) and the Params field each
#: sets. ``thrust_scale`` multiplies the preset's F_peak (a nuisance: the athlete's force
#: level). ``recovery_blend`` may be ``linear``: the shape family extended past its ends
#: (see :class:`rowbayes.sim.Params`), so that an athlete at 0 or 1 is an interior point.
PARAMETERS = MappingProxyType(
    {
        "alpha": (("log",), "alpha"),
        "beta": (("log",), "beta"),
        "recovery_blend": (("logit", "linear"), "recovery_blend"),
        "drive_fraction": (("logit",), "drive_fraction"),
        "thrust_scale": (("log",), "F_peak"),
    }
)
LEVELS = ("athlete", "pooled", "fixed")
#: Observable per-stroke quantities: the stroke features plus GPS speed (the stroke's mean
#: speed [m/s]) and oarlock power (the crew's mean propulsive power over the stroke [W]).
OBSERVABLES = (*FEATURES, "gps_speed", "stroke_power")


@dataclass(frozen=True)
class Normal:
    """A normal prior on the transformed (log / logit / linear) scale."""

    loc: float
    scale: float


@dataclass(frozen=True)
class ParamSpec:
    """How one parameter is treated.

    ``athlete``: per-athlete values with hyperpriors ``loc ~ Normal``,
    ``scale = scale_min + HalfNormal(scale_prior)``; non-centred (transformed value =
    loc + scale · z, z ~ N(0, 1): best where each athlete's data are weak) unless ``centered``
    (transformed value u ~ Normal(loc, scale): best where each athlete's data pin the
    parameter down). ``scale_min`` (centred only, default 0) is the least spread the cohort
    is assumed to have: without it, a centred cohort whose values are all but equal makes a
    funnel at scale → 0 that NUTS cannot enter;
    ``pooled``: one value for all athletes with a Normal prior on the transformed scale;
    ``fixed``: ``value`` on the natural scale.
    """

    name: str
    level: str
    transform: str
    loc: Normal | None = None
    scale_prior: float | None = None
    value: float | None = None
    centered: bool = False
    scale_min: float = 0.0

    @property
    def prior_sd(self) -> float:
        """Prior sd of one athlete's value on the transformed scale: loc + scale·z with
        scale = m + e, e ~ HalfNormal(s), has variance loc_sd² + E[scale²], E[scale²] =
        m² + 2 m s √(2/π) + s² (a pooled value: loc_sd). Not defined for a fixed parameter."""
        if self.loc is None:
            raise ValueError(f"{self.name} is fixed: it has no prior")
        s, m = self.scale_prior or 0.0, self.scale_min
        return math.sqrt(self.loc.scale**2 + m**2 + 2.0 * m * s * math.sqrt(2.0 / math.pi) + s**2)


@dataclass(frozen=True)
class Discrepancy:
    """Model discrepancy from a measured error budget (docs/error_budget.md).

    Each observed feature f gains an offset that the simulator cannot explain,
    ``level_f (athlete_f z_af + cohort_f z_f)`` with z ~ N(0, 1): one per athlete (where the
    sensor sits, how it is mounted, the day's drag, the athlete's force curve and mass) and one
    shared by the cohort (integrator, pipeline conventions). ``athlete`` and ``cohort`` are sds
    as fractions of the feature's typical value ``level_f`` (its median over the data), one per
    entry of ``ModelSpec.features`` [-]; 0 for a feature with no offset.
    """

    athlete: tuple[float, ...]
    cohort: tuple[float, ...]


@dataclass(frozen=True)
class ModelSpec:
    """A validated model config (see ``models/*.toml``). Hashable: it is a static argument of
    the jitted simulator calls."""

    name: str
    preset: str
    overrides: tuple[tuple[str, object], ...] = ()
    parameters: tuple[ParamSpec, ...] = ()
    features: tuple[str, ...] = ()
    likelihood: str = "student_t"
    nu: float = 5.0
    noise_prior: float = 1.0
    discrepancy: Discrepancy | None = None
    n_drive: int = 16
    n_recovery: int = 16
    rate_bin_spm: float = 2.0
    # NUTS's target acceptance when a fit gives none: how to sample, not what the model is,
    # so it is left out of equality and of the hash that keys compiled programs
    target_accept: float = field(default=0.8, compare=False)
    source: str = ""

    def __post_init__(self):
        if isinstance(self.overrides, dict):  # accept a mapping, store it hashably
            object.__setattr__(self, "overrides", tuple(sorted(self.overrides.items())))

    def param(self, name: str) -> ParamSpec:
        for p in self.parameters:
            if p.name == name:
                return p
        raise KeyError(name)

    @property
    def inferred(self) -> tuple[ParamSpec, ...]:
        return tuple(p for p in self.parameters if p.level != "fixed")

    def base_params(self):
        return preset(self.preset, **dict(self.overrides))

    def as_dict(self) -> dict:
        """Plain data (for the posterior file's attributes)."""
        return {
            "name": self.name,
            "preset": self.preset,
            "overrides": dict(self.overrides),
            "parameters": {
                p.name: {
                    k: v
                    for k, v in (
                        ("level", p.level),
                        ("transform", p.transform),
                        ("loc", None if p.loc is None else [p.loc.loc, p.loc.scale]),
                        ("scale_prior", p.scale_prior),
                        ("value", p.value),
                        ("centered", p.centered if p.level == "athlete" else None),
                        ("scale_min", p.scale_min or None),
                    )
                    if v is not None
                }
                for p in self.parameters
            },
            "features": list(self.features),
            "likelihood": {
                "family": self.likelihood,
                "nu": self.nu,
                "noise_prior": self.noise_prior,
                **({} if self.discrepancy is None else {"discrepancy": self._budget()}),
            },
            "simulator": {"n_drive": self.n_drive, "n_recovery": self.n_recovery},
            "data": {"rate_bin_spm": self.rate_bin_spm},
            "sampler": {"target_accept": self.target_accept},
        }

    def _budget(self) -> dict:
        d = self.discrepancy
        return {
            level: dict(zip(self.features, getattr(d, level), strict=True))
            for level in ("athlete", "cohort")
        }


def _err(source, key, problem, fix=None):
    return InputError(problem, path=source or None, column=key, fix=fix)


def _table(d, key, source) -> dict:
    v = d.get(key, {})
    if not isinstance(v, dict):
        raise _err(source, key, "must be a table", f"write [{key}] ... in the TOML file")
    return v


def _unknown(d: dict, allowed, prefix, source):
    for k in d:
        if k not in allowed:
            raise _err(
                source,
                f"{prefix}{k}",
                "unknown key",
                f"allowed here: {', '.join(sorted(allowed))}",
            )


def _number(d, key, prefix, source, *, positive=False, default=None):
    if key not in d:
        if default is None:
            raise _err(source, f"{prefix}{key}", "missing", "give a number")
        return default
    v = d[key]
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise _err(source, f"{prefix}{key}", f"{v!r} is not a number")
    if positive and not v > 0:
        raise _err(source, f"{prefix}{key}", f"{v!r} must be positive")
    return float(v)


def parse_model_spec(d: dict, source: str = "") -> ModelSpec:
    """Validate a config dict (the parsed TOML); errors name the offending key."""
    _unknown(d, {"model", "simulator", "likelihood", "data", "sampler", "parameters"}, "", source)
    m = _table(d, "model", source)
    _unknown(m, {"name", "preset", "overrides"}, "model.", source)
    name = m.get("name", Path(source).stem if source else "model")
    pre = m.get("preset")
    if pre is None:
        raise _err(source, "model.preset", "missing", f"give one of {', '.join(PRESETS)}")
    if pre not in PRESETS:
        raise _err(source, "model.preset", f"{pre!r} is not a preset", f"use {', '.join(PRESETS)}")
    overrides = dict(_table(m, "overrides", source))
    try:
        preset(pre, **overrides)
    except ValueError as err:
        raise _err(source, "model.overrides", str(err)) from None

    sim = _table(d, "simulator", source)
    _unknown(sim, {"n_drive", "n_recovery"}, "simulator.", source)
    n_drive = int(_number(sim, "n_drive", "simulator.", source, positive=True, default=16))
    n_recovery = int(_number(sim, "n_recovery", "simulator.", source, positive=True, default=16))

    lik = _table(d, "likelihood", source)
    _unknown(lik, {"family", "nu", "noise_prior", "discrepancy", "features"}, "likelihood.", source)
    family = lik.get("family", "student_t")
    if family not in ("student_t", "normal"):
        raise _err(source, "likelihood.family", f"{family!r} unknown", "use student_t or normal")
    nu = _number(lik, "nu", "likelihood.", source, positive=True, default=5.0)
    noise_prior = _number(lik, "noise_prior", "likelihood.", source, positive=True, default=1.0)
    feats = lik.get("features")
    if not isinstance(feats, list) or not feats:
        raise _err(source, "likelihood.features", "must be a non-empty list of feature names")
    for f in feats:
        if f not in OBSERVABLES:
            raise _err(
                source,
                "likelihood.features",
                f"{f!r} is not a feature",
                f"choose from {', '.join(OBSERVABLES)}",
            )

    discrepancy = _discrepancy(lik, tuple(feats), source) if "discrepancy" in lik else None
    if discrepancy is not None and family != "normal":
        raise _err(
            source,
            "likelihood.family",
            "a [likelihood.discrepancy] needs the normal family (its offsets are integrated out)",
            'set family = "normal"',
        )

    data = _table(d, "data", source)
    _unknown(data, {"rate_bin_spm"}, "data.", source)
    rate_bin = _number(data, "rate_bin_spm", "data.", source, positive=True, default=2.0)

    sampler = _table(d, "sampler", source)
    _unknown(sampler, {"target_accept"}, "sampler.", source)
    target_accept = _number(sampler, "target_accept", "sampler.", source, default=0.8)
    if not 0.0 < target_accept < 1.0:
        raise _err(source, "sampler.target_accept", f"{target_accept!r} is not in (0, 1)")

    params = []
    for pname, pd in _table(d, "parameters", source).items():
        prefix = f"parameters.{pname}."
        if pname not in PARAMETERS:
            raise _err(
                source,
                f"parameters.{pname}",
                "unknown parameter",
                f"choose from {', '.join(PARAMETERS)}",
            )
        if not isinstance(pd, dict):
            raise _err(source, f"parameters.{pname}", "must be a table")
        level = pd.get("level")
        if level not in LEVELS:
            raise _err(source, f"{prefix}level", f"{level!r} unknown", f"use {', '.join(LEVELS)}")
        allowed = PARAMETERS[pname][0]
        transform = pd.get("transform", allowed[0])
        if transform not in allowed:
            raise _err(
                source,
                f"{prefix}transform",
                f"{transform!r} is not a transform of {pname}",
                f"use {' or '.join(repr(t) for t in allowed)}",
            )
        if level == "fixed":
            _unknown(pd, {"level", "value"}, prefix, source)
            params.append(
                ParamSpec(pname, level, transform, value=_number(pd, "value", prefix, source))
            )
            continue
        _unknown(
            pd, {"level", "loc", "scale", "centered", "scale_min", "transform"}, prefix, source
        )
        loc = pd.get("loc")
        if not (isinstance(loc, list) and len(loc) == 2):
            raise _err(
                source, f"{prefix}loc", f"must be [mean, sd] of a Normal on the {transform} scale"
            )
        loc_n = Normal(
            _number({"[0]": loc[0]}, "[0]", prefix + "loc", source),
            _number({"[1]": loc[1]}, "[1]", prefix + "loc", source, positive=True),
        )
        scale = None
        if level == "athlete":
            scale = _number(pd, "scale", prefix, source, positive=True)
        else:
            for key in ("scale", "centered", "scale_min"):
                if key in pd:
                    raise _err(source, prefix + key, f"only athlete-level parameters have {key}")
        centered = pd.get("centered", False)
        if not isinstance(centered, bool):
            raise _err(source, f"{prefix}centered", "must be true or false")
        scale_min = 0.0
        if "scale_min" in pd:
            scale_min = _number(pd, "scale_min", prefix, source, positive=True)
            if not centered:
                raise _err(
                    source,
                    f"{prefix}scale_min",
                    "only centred parameters have a least spread",
                    "add centered = true or remove scale_min",
                )
        params.append(
            ParamSpec(
                pname,
                level,
                transform,
                loc=loc_n,
                scale_prior=scale,
                centered=centered,
                scale_min=scale_min,
            )
        )
    if not any(p.level != "fixed" for p in params):
        raise _err(
            source, "parameters", "nothing to infer", "give at least one athlete/pooled parameter"
        )
    for p in params:
        if p.name == "recovery_blend" and preset(pre, **overrides).recovery_shape != "blend":
            raise _err(
                source,
                "model.overrides",
                "recovery_blend is inferred but the recovery shape is not 'blend'",
                'set recovery_shape = "blend"',
            )
    return ModelSpec(
        name=str(name),
        preset=pre,
        overrides=overrides,
        parameters=tuple(params),
        features=tuple(feats),
        likelihood=family,
        nu=nu,
        noise_prior=noise_prior,
        discrepancy=discrepancy,
        n_drive=n_drive,
        n_recovery=n_recovery,
        rate_bin_spm=rate_bin,
        target_accept=target_accept,
        source=source,
    )


def _discrepancy(lik: dict, feats: tuple[str, ...], source) -> Discrepancy:
    """``[likelihood.discrepancy]``: ``athlete`` and ``cohort`` tables of feature -> sd as a
    fraction of the feature's typical value (features left out: 0)."""
    key = "likelihood.discrepancy"
    table = lik["discrepancy"]
    if not isinstance(table, dict):
        raise _err(
            source,
            key,
            "must be a table with `athlete` and `cohort` tables of feature = fraction",
            "see models/seed_hull_imu.toml and docs/error_budget.md",
        )
    _unknown(table, {"athlete", "cohort"}, key + ".", source)
    out = {}
    for level in ("athlete", "cohort"):
        sub = table.get(level, {})
        if not isinstance(sub, dict):
            raise _err(source, f"{key}.{level}", "must be a table of feature = fraction")
        _unknown(sub, set(feats), f"{key}.{level}.", source)
        vals = []
        for f in feats:
            v = _number(sub, f, f"{key}.{level}.", source, default=0.0)
            if v < 0:
                raise _err(source, f"{key}.{level}.{f}", f"{v!r} must be >= 0")
            vals.append(v)
        out[level] = tuple(vals)
    return Discrepancy(**out)


def load_model_spec(path: str | Path) -> ModelSpec:
    """Read and validate a ``models/*.toml`` file."""
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise InputError(
            "model config not found", path=path, fix="see models/ for the shipped configs"
        ) from None
    except IsADirectoryError:
        raise InputError(
            "is a folder, not a model config", path=path, fix="give a .toml file in it"
        ) from None
    except UnicodeDecodeError:
        raise InputError("not a UTF-8 TOML file", path=path) from None
    try:
        d = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise InputError(f"invalid TOML ({err})", path=path) from None
    return parse_model_spec(d, str(path))


def spec_from_config(config: dict, source: str = "") -> ModelSpec:
    """The :class:`ModelSpec` a fit stored with its posterior (:meth:`ModelSpec.as_dict`, the
    posterior file's ``config`` attribute as :func:`rowbayes.infer.read_config` returns it),
    put back into the TOML layout and validated by :func:`parse_model_spec`: a stored config
    is read by the same rules as a ``models/*.toml`` file."""
    need = ("preset", "parameters", "features")
    if not isinstance(config, dict) or any(k not in config for k in need):
        raise InputError(
            "the file holds no model config (its `config` attribute lacks "
            f"{', '.join(k for k in need if not isinstance(config, dict) or k not in config)})",
            path=source or None,
            fix="use a posterior written by `rowbayes fit`",
        )
    lik = dict(config.get("likelihood", {}))
    lik["features"] = list(config["features"])
    params = {}
    for name, p in config["parameters"].items():
        p = dict(p)
        if p.get("level") == "fixed":
            params[name] = {k: p[k] for k in ("level", "value") if k in p}
            continue
        if "scale_prior" in p:
            p["scale"] = p.pop("scale_prior")
        params[name] = p
    toml = {
        "model": {
            "name": config.get("name", "model"),
            "preset": config["preset"],
            "overrides": dict(config.get("overrides", {})),
        },
        "simulator": dict(config.get("simulator", {})),
        "likelihood": lik,
        "data": dict(config.get("data", {})),
        "sampler": dict(config.get("sampler", {})),
        "parameters": params,
    }
    return parse_model_spec(toml, source)
