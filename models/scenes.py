"""Scenes and their probabilistic model: what the data contain decides what it holds.

A scene is one kind of experiment (DESIGN.md §3). The model of a set of
datasets is the union of their scenes and holds only the parameters those
data inform:

================  ==========================================================
column            ``p = K·µd_ref``; ``b`` if the velocity varies; ``c_rh`` if
                  the humidity varies; ``sigma_column`` (unless the file gives
                  ``force_sd_N``)
slider            ``mu_ref_slider``; ``b_slider`` / ``c_rh_slider`` likewise;
                  ``sigma_slider``
stickslip         ``K·µs0`` and ``K·βs`` (``βs`` needs two velocities or more);
                  ``c_rh_s`` (on µs0) if the humidity varies; ``sigma_stickslip``
static            tripod: ``mu_s_static``, ``sigma_tilt``; static Janssen:
                  ``K·µs_static``, ``sigma_static``
================  ==========================================================

``K`` is held by every scene whose force involves it (column, stickslip,
static Janssen); it is one parameter in a joint fit.

Parameterisation. The column and stick-slip forces depend on ``K`` and a
friction coefficient ``µ`` only through the product ``z = K·µ``. Sampling
``(K, µ)`` would put NUTS on a curved ridge; instead the model samples
``(K, z)`` with the same joint prior written in those variables,
``π(K, z) = π_K(K) · π_µ(z/K) / K`` (the ``1/K`` is the Jacobian), and
reports ``µ = z/K`` as a deterministic. Where only the product is
identified, ``z`` is sharp and ``K`` follows its prior; where other data
(tripod and static Janssen, or a slider in the gap models) pin ``µ`` the same
model identifies ``K``.

Likelihoods:

- column and static Janssen forces: ``log F ~ Normal(log F_ε, σ)``
  (multiplicative noise), or the per-point ``force_sd_N / force_N``;
- slider and tripod: absolute noise on ``µ`` and on the angle [deg];
- stick-slip rows: ``log F_max ~ Normal(log(F_min + kV t_stick(θ)), σ)``
  with ``t_stick`` from the implicit solve of :mod:`.stick`; rows recorded
  as steady add ``log Φ(−max_t g / (σ F_min))``, the probability that the
  strength never catches the load (smooth through the transition).
"""

import math
from dataclasses import dataclass, field

import numpy as np

from .constants import PAPER, Constants
from .janssen import invert_janssen
from .priors import DEFAULT_PRIORS, Prior, prior_for

__all__ = [
    "DEFAULT_HEIGHT_M",
    "PRODUCTS",
    "ModelSpec",
    "held_parameters",
    "build_model",
    "default_prior_table",
]

#: Column height when a stick-slip file gives none: 380 g of beads, H = 4.3 R.
DEFAULT_HEIGHT_M = 0.077

#: Friction parameters that enter a force only as ``K × parameter``, and the
#: name of the sampled product.
PRODUCTS = {
    "mu_d_ref": "p",
    "b": "q_b",
    "c_rh": "q_rh",
    "mu_s0": "p_s0",
    "beta_s": "q_s",
    "c_rh_s": "q_rh_s",
    "mu_s_static": "p_static",
}


@dataclass
class ModelSpec:
    """A built model and what it holds.

    Attributes
    ----------
    model : pymc.Model
    parameters : list of str
        Reported scalar parameters (free ones and their products ``p``...),
        in a stable order.
    fixed : dict
        Parameters fixed by the user (``--set``), with their values.
    priors : dict
        Prior of each held parameter.
    scenes : list of str
        Scenes in the model.
    observed : dict
        Data frame behind each observed variable (``obs_column``...), and
        ``steady_rows`` for stick-slip rows recorded as steady; for figures.
    constants : Constants
    initvals : dict
        Starting point of the samplers (the paper's inversions of the data).
    """

    model: object
    parameters: list
    fixed: dict
    priors: dict
    scenes: list
    observed: dict = field(default_factory=dict)
    constants: Constants = PAPER
    initvals: dict = field(default_factory=dict)


def _frames_by_kind(datasets):
    import pandas as pd

    kinds = {}
    for ds in datasets:
        kinds.setdefault(ds.kind, []).append(ds.frame)
    return {k: pd.concat(v, ignore_index=True) for k, v in kinds.items()}


def _varies(frame, column) -> bool:
    return column in frame and frame[column].nunique(dropna=True) > 1


def _stick_rows(frame):
    steady = frame["regime"].eq("steady") if "regime" in frame else False
    return frame[~steady & frame["force_max_N"].notna()]


def held_parameters(datasets, *, fixed=None) -> list[str]:
    """Names of the parameters the model of ``datasets`` holds (free or fixed).

    Parameters
    ----------
    datasets : list of Dataset
        Loaded datasets (``.kind`` and ``.frame``).
    fixed : dict, optional
        Parameters fixed with ``--set``; they are still listed.

    Returns
    -------
    list of str
        In the order K, friction parameters, noise terms.
    """
    frames = _frames_by_kind(datasets)
    names = []
    if {"column", "stickslip", "static_janssen"} & frames.keys():
        names.append("K")
    if "column" in frames:
        f = frames["column"]
        names.append("mu_d_ref")
        names += ["b"] if _varies(f, "velocity_um_s") else []
        names += ["c_rh"] if _varies(f, "rh_pct") else []
        names += [] if "force_sd_N" in f else ["sigma_column"]
    if "slider" in frames:
        f = frames["slider"]
        names.append("mu_ref_slider")
        names += ["b_slider"] if _varies(f, "velocity_um_s") else []
        names += ["c_rh_slider"] if _varies(f, "rh_pct") else []
        names.append("sigma_slider")
    if "stickslip" in frames:
        f = frames["stickslip"]
        names.append("mu_s0")
        names += ["beta_s"] if _stick_rows(f)["velocity_um_s"].nunique() > 1 else []
        names += ["c_rh_s"] if _varies(f, "rh_pct") else []
        names += [] if "force_max_sd_N" in f else ["sigma_stickslip"]
    if {"tripod", "static_janssen"} & frames.keys():
        names.append("mu_s_static")
    if "tripod" in frames:
        names.append("sigma_tilt")
    if "static_janssen" in frames:
        names += [] if "force_sd_N" in frames["static_janssen"] else ["sigma_static"]
    return names


class _Builder:
    """Declares the variables of one model (inside an active ``pm.Model``)."""

    def __init__(self, *, priors, fixed, initial, constants):
        self.priors, self.fixed, self.initial = priors, fixed, initial
        self.constants = constants
        self.used_priors: dict[str, Prior] = {}
        self.initvals: dict[str, float] = {}
        self.reported: list[str] = []
        self.K = None

    def plain(self, name):
        """A parameter sampled directly from its prior (or fixed)."""
        import pymc as pm

        if name in self.fixed:
            return float(self.fixed[name])
        prior = prior_for(name, self.priors)
        self.used_priors[name] = prior
        self.reported.append(name)
        if name in self.initial:
            self.initvals[name] = self.initial[name]
        return getattr(pm, prior.dist)(name, **prior.args)

    def times_k(self, name):
        """``K × parameter`` sampled as the product (see the module docstring)."""
        import pymc as pm
        import pytensor.tensor as pt

        product = PRODUCTS[name]
        K = self.K
        if name in self.fixed:
            value = K * float(self.fixed[name])
            if not isinstance(K, float):
                self.reported.append(product)
                return pm.Deterministic(product, value)
            return value
        prior = prior_for(name, self.priors)
        self.used_priors[name] = prior
        k_center = self.initial.get("K", prior_for("K", self.priors).center())
        start = self.initial.get(product, k_center * prior.center())
        # Flat priors need a starting point: the data-driven one, else the prior's centre.
        self.initvals[product] = max(start, 1e-6) if prior.positive else start
        z = pm.HalfFlat(product) if prior.positive else pm.Flat(product)
        mu = z / K
        # Joint prior of (K, µ) written in (K, z): π_µ(z/K) · |∂µ/∂z| = π_µ(z/K) / K.
        pm.Potential(f"prior_{name}", pm.logp(prior.pymc_dist(), mu) - pt.log(K))
        pm.Deterministic(name, mu)
        self.reported += [name, product] if product in ("p", "p_s0") else [name]
        return z


def _initial_values(frames, constants):
    """Data-driven starting points: the paper's inversion of each force."""
    init = {}
    if "column" in frames:
        f = frames["column"]
        p = invert_janssen(f["force_N"], f["height_mm"] * 1e-3, direction=f["direction"],
                           constants=constants)
        if np.isfinite(p).any():
            init["p"] = float(np.nanmedian(p))
    if "stickslip" in frames:
        f = _stick_rows(frames["stickslip"])
        h = f["height_mm"] * 1e-3 if "height_mm" in f else DEFAULT_HEIGHT_M
        kmu = invert_janssen(f["force_max_N"], h, constants=constants)
        t = ((f["force_max_N"] - f["force_min_N"])
             / (constants.stiffness_N_m * f["velocity_um_s"] * 1e-6))
        ok = np.isfinite(kmu) & (t > 0)
        if ok.sum() >= 2 and np.ptp(np.log10(t[ok])) > 0:
            slope, icpt = np.polyfit(np.log10(t[ok]), kmu[ok], 1)
            init["p_s0"], init["q_s"] = float(icpt), float(max(slope, 1e-4))
        elif ok.any():
            init["p_s0"] = float(np.median(kmu[ok]))
    if "static_janssen" in frames:
        f = frames["static_janssen"]
        p = invert_janssen(f["force_N"], f["height_mm"] * 1e-3, direction=f["direction"],
                           constants=constants)
        if np.isfinite(p).any():
            init["p_static"] = float(np.nanmedian(p))
    if "tripod" in frames:
        init["mu_s_static"] = float(np.tan(np.radians(frames["tripod"]["tilt_deg"])).mean())
    return init


def build_model(datasets, *, priors=None, fixed=None, constants: Constants = PAPER) -> ModelSpec:
    """Build the PyMC model of the union of the datasets' scenes.

    Parameters
    ----------
    datasets : list of Dataset
        Loaded, validated datasets.
    priors : dict, optional
        ``{name: Prior}`` overriding :data:`~.priors.DEFAULT_PRIORS`.
    fixed : dict, optional
        ``{name: value}`` parameters fixed instead of sampled.
    constants : Constants
        Geometry and material constants.

    Returns
    -------
    ModelSpec
    """
    import pymc as pm
    import pytensor.tensor as pt

    from .friction import mu_dynamic
    from .janssen import log_janssen_force
    from .stick import peak_gap_tensor, stick_time_tensor

    priors, fixed = dict(priors or {}), dict(fixed or {})
    frames = _frames_by_kind(datasets)
    held = held_parameters(datasets)
    unknown = set(fixed) - set(held) - set(PRODUCTS.values())
    if unknown:
        raise ValueError(f"--set {', '.join(sorted(unknown))}: not a parameter of this "
                         f"model (it holds {', '.join(held)})")
    init = _initial_values(frames, constants)
    b = _Builder(priors=priors, fixed=fixed, initial=init, constants=constants)
    observed = {}
    c = constants
    with pm.Model() as model:
        if "K" in held:
            b.K = b.plain("K")
        if "column" in frames:
            f = frames["column"]
            h = f["height_mm"].to_numpy() * 1e-3
            p = b.times_k("mu_d_ref")
            if "b" in held:
                p = p + b.times_k("b") * np.log10(f["velocity_um_s"].to_numpy() / c.v_ref_um_s)
            if "c_rh" in held:
                p = p + b.times_k("c_rh") * (f["rh_pct"].to_numpy() - c.rh_ref_pct)
            log_f = log_janssen_force(h, p=p, direction=f["direction"].to_numpy(),
                                      constants=c)
            sigma = (f["force_sd_N"] / f["force_N"]).to_numpy() if "force_sd_N" in f \
                else b.plain("sigma_column")
            pm.Normal("obs_column", mu=log_f, sigma=sigma,
                      observed=np.log(f["force_N"].to_numpy()))
            observed["obs_column"] = f
        if "slider" in frames:
            f = frames["slider"]
            mu_ref = b.plain("mu_ref_slider")
            slope = b.plain("b_slider") if "b_slider" in held else 0.0
            c_rh = b.plain("c_rh_slider") if "c_rh_slider" in held else 0.0
            rh = f["rh_pct"].to_numpy() if "rh_pct" in f else None
            mu = mu_dynamic(f["velocity_um_s"].to_numpy(), rh, mu_ref=mu_ref, b=slope,
                            c_rh=c_rh, constants=c)
            pm.Normal("obs_slider", mu=mu * pt.ones(len(f)), sigma=b.plain("sigma_slider"),
                      observed=f["mu"].to_numpy())
            observed["obs_slider"] = f
        if "stickslip" in frames:
            f = frames["stickslip"]
            h = f["height_mm"].to_numpy() * 1e-3 if "height_mm" in f else \
                np.full(len(f), DEFAULT_HEIGHT_M)
            p_s0 = b.times_k("mu_s0")
            if "c_rh_s" in held:
                p_s0 = p_s0 + b.times_k("c_rh_s") * (f["rh_pct"].to_numpy() - c.rh_ref_pct)
            q_s = b.times_k("beta_s") if "beta_s" in held else 0.0
            if "beta_s" in held:
                pm.Deterministic("alpha", 2 * math.log10(math.e) * h.mean() * q_s / c.radius_m)
            p_s0 = p_s0 * pt.ones(len(f))
            sigma = b.plain("sigma_stickslip") if "sigma_stickslip" in held else None
            stick = (~f["regime"].eq("steady") & f["force_max_N"].notna()).to_numpy() \
                if "regime" in f else f["force_max_N"].notna().to_numpy()
            v, fmin = f["velocity_um_s"].to_numpy(), f["force_min_N"].to_numpy()
            if stick.any():
                t, _ = stick_time_tensor(velocity_um_s=v[stick], force_min_N=fmin[stick],
                                         height_m=h[stick], p_s0=p_s0[stick], q_s=q_s,
                                         constants=c)
                fmax = fmin[stick] + c.stiffness_N_m * v[stick] * 1e-6 * t
                obs = f["force_max_N"].to_numpy()[stick]
                s = (f["force_max_sd_N"].to_numpy()[stick] / obs) if sigma is None else sigma
                pm.Normal("obs_stickslip", mu=pt.log(fmax), sigma=s, observed=np.log(obs))
                kmu_inverted = invert_janssen(obs, h[stick], constants=c)
                pm.Deterministic("mu_s_inverted", kmu_inverted / b.K)
                observed["obs_stickslip"] = f[stick].assign(height_m=h[stick])
            if (~stick).any():
                gap = peak_gap_tensor(velocity_um_s=v[~stick], force_min_N=fmin[~stick],
                                      height_m=h[~stick], p_s0=p_s0[~stick], q_s=q_s,
                                      constants=c)
                scale = (sigma if sigma is not None else 0.05) * fmin[~stick]
                pm.Potential("steady_rows", pm.logcdf(pm.Normal.dist(0.0, 1.0),
                                                      -gap / scale).sum())
            if (~stick).any():
                observed["steady_rows"] = f[~stick].assign(height_m=h[~stick])
        if {"tripod", "static_janssen"} & frames.keys():
            # K·µs only where static Janssen data involve K; a tripod alone sees µs.
            if "static_janssen" in frames:
                p_static = b.times_k("mu_s_static")
                mu_static = p_static / b.K
            else:
                mu_static = b.plain("mu_s_static")
        if "tripod" in frames:
            f = frames["tripod"]
            angle = pt.arctan(mu_static) * (180.0 / math.pi)
            pm.Normal("obs_tripod", mu=angle * pt.ones(len(f)), sigma=b.plain("sigma_tilt"),
                      observed=f["tilt_deg"].to_numpy())
            observed["obs_tripod"] = f
        if "static_janssen" in frames:
            f = frames["static_janssen"]
            log_f = log_janssen_force(f["height_mm"].to_numpy() * 1e-3, p=p_static,
                                      direction=f["direction"].to_numpy(), constants=c)
            sigma = (f["force_sd_N"] / f["force_N"]).to_numpy() if "force_sd_N" in f \
                else b.plain("sigma_static")
            pm.Normal("obs_static_janssen", mu=log_f, sigma=sigma,
                      observed=np.log(f["force_N"].to_numpy()))
            observed["obs_static_janssen"] = f

    return ModelSpec(model=model, parameters=b.reported, fixed=fixed, priors=b.used_priors,
                     scenes=sorted({ds.scene for ds in datasets}), observed=observed,
                     constants=constants, initvals=b.initvals)


def default_prior_table(names):
    """``[(name, prior, rationale)]`` for ``janssen check``."""
    from .priors import RATIONALE

    return [(n, DEFAULT_PRIORS.get(n), RATIONALE.get(n, "")) for n in names]

