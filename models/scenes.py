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
                  ``c_rh_s`` (on µs0) if the humidity varies, ``c_rh_beta_s`` (on
                  βs) if the stick-slip rows span RH; the F_min level ``f_min``
                  (``f_min_slope`` over two velocities or more) and its noise
                  ``sigma_f_min``; ``sigma_stickslip`` (:mod:`.scene_stickslip`)
slider_stickslip  a slider on a spring (strength ``F_N µs(t)``, per-file ``k`` and
                  ``F_N``): ``mu_s0_slider``, ``beta_s_slider`` (when the stick
                  times vary), ``sigma_slider_stickslip``; no ``K``
static            tripod: ``mu_s_static``, ``sigma_tilt``; static Janssen:
                  ``K·µs_static``, ``sigma_static``
wall_stress       the column's law (``K``, ``µd_ref``, ``b``, ``c_rh``: its rows and
                  the column's are one law) and ``sigma_wall_stress``
                  (:mod:`.scene_wall_stress`); ``σ_rr = K·σ_zz`` sees ``K`` apart
                  from ``K·µ``
================  ==========================================================

``K`` is held by every scene whose force involves it (column, stickslip,
static Janssen, wall stress); it is one parameter in a joint fit.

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
- slider: relative noise on ``µ`` (sd ``σ·µ``); tripod: absolute noise on the angle [deg];
- stick-slip rows: ``log F_max ~ Normal(log(F_min(V) + kV t_stick(θ)), σ)``
  with ``F_min(V)`` the fitted level (observed with noise ``sigma_f_min``) and
  ``t_stick`` from the implicit solve of :mod:`.stick`, continued smoothly
  past the tangency where a proposal leaves a row without a root
  (:func:`.stick.continued_stick_time`: continuous, bounded slope); rows recorded
  as steady add ``log Φ(−max_t g / s)``, the probability that the strength never
  catches the load, with the scale ``s`` of :mod:`.scene_stickslip`;
- slider stick-slip rows: the same, with ``t_stick`` the root of ``F_N µs(t) −
  F_min − kVt`` (:func:`.stick.solve_slider_stick_time`), each row's own
  ``F_min`` and each file's ``k`` and ``F_N``; the steady rows' ``max g`` is in
  closed form.

The stick-slip scenes live in :mod:`.scene_stickslip`, the variable declarations
(products, mirrored and AR(1) parameters) in :mod:`.model_builder`; the names
this module re-exports from them are those its callers have always imported here.
"""

import math
from dataclasses import dataclass, field

import numpy as np

from .constants import PAPER, Constants
from .friction import humidity_offset, mu_dynamic_at, velocity_decades
from .janssen import invert_janssen, log_janssen_force
from .model_builder import PRODUCTS, Builder, frames_by_kind, least_squares, varies
from .pooling import (
    centred_where_pinned,
    declare_product,
    k_run_factor,
    plan_pooling,
    run_values_at,
)
from .priors import DEFAULT_PRIORS, RATIONALE, k_prior_defaults, prior_for
from .scene_stickslip import (
    DEFAULT_HEIGHT_M,
    MIN_AR_CYCLES,
    column_stickslip,
    previous_cycle,
    record_names,
    slider_loading_start,
    slider_stick_times,
    slider_stickslip,
    slider_stickslip_held,
    slider_stickslip_initial,
    stickslip_held,
    stickslip_initial,
)
from .scene_wall_stress import wall_stress_held, wall_stress_initial, wall_stress_likelihood

__all__ = [
    "DEFAULT_HEIGHT_M",
    "PRODUCTS",
    "COLUMN_LAWS",
    "ModelSpec",
    "held_parameters",
    "fixable_products",
    "build_model",
    "default_prior_table",
    "column_product",
    "k_anchor_velocity",
    "slider_loading_start",
    "slider_stick_times",
    "record_names",
    "previous_cycle",
    "MIN_AR_CYCLES",
]

#: How the column's wall friction relates to the slider's (DESIGN.md §4):
#: ``own``: its own law µd_ref + b·log10(V/V_ref) (no slider needed);
#: ``shared``: K constant, the slider's b (and humidity slope), own level;
#: ``K_moves``: the slider's b, K(V) = K_dyn·(V/V_anchor)^κ, a power law (κ =
#: d log10 K / d log10 V), K_dyn the flowing column's K at a velocity of the data
#: (:func:`k_anchor_velocity`), a parameter of its own: the static K (tripod, static
#: Janssen) is not tied to it (:func:`_k_moves_product`);
#: ``mu_differs``: K constant, the column's own b_col.
COLUMN_LAWS = ("own", "shared", "K_moves", "mu_differs")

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
    init_scales : dict
        Typical scale of each free variable (from its prior), for jittering
        the chains' starting points by a fraction of it.
    shared : dict
        PyTensor shared variables of the graph that may be changed without
        rebuilding it: ``k_anchor_decades`` = log10(V_anchor/V_ref) of K_moves.
    pool : RunPlan, optional
        The runs of the pooled parameters (``--pool``, :mod:`.pooling`): each is a
        vector over its runs in the posterior, its population in ``parameters``.
    """

    model: object
    parameters: list
    fixed: dict
    priors: dict
    scenes: list
    observed: dict = field(default_factory=dict)
    constants: Constants = PAPER
    initvals: dict = field(default_factory=dict)
    init_scales: dict = field(default_factory=dict)
    shared: dict = field(default_factory=dict)
    pool: object = None

    def chain_initvals(self, chains: int, seed: int, *, spread: float = 0.1) -> list:
        """One starting point per chain: the data-driven one, jittered by
        ``spread`` × each variable's prior scale (PyMC's own ±1 jitter in the
        unconstrained space would throw a b ~ 0.01 out to ±1)."""
        rng = np.random.default_rng([seed, 0x1A55E])
        points = []
        for _ in range(chains):
            point = {}
            for name, value in self.initvals.items():
                if np.ndim(value):  # one value per run (--pool): each jittered alike
                    value = np.asarray(value, float)
                    trial = value + spread * self.init_scales[name] * rng.uniform(
                        -1, 1, size=value.shape)
                    point[name] = np.where((value <= 0) | (trial > 0), trial, value)
                    continue
                trial = value + spread * self.init_scales[name] * rng.uniform(-1, 1)
                point[name] = trial if (value <= 0 or trial > 0) else value
            points.append(point)
        return points


def fixable_products(datasets, held) -> dict:
    """``{product: parameter}`` of the products ``K × parameter`` the model samples
    (and ``--set`` may fix): those of held parameters that enter a force with K.
    A tripod alone sees µs without K, so ``p_static`` needs static Janssen data."""
    kinds = {ds.kind for ds in datasets}
    return {PRODUCTS[n]: n for n in held if n in PRODUCTS and "K" in held
            and (n != "mu_s_static" or "static_janssen" in kinds)}


def held_parameters(datasets, *, column_law="own") -> list[str]:
    """Names of the parameters the model of ``datasets`` holds (free or fixed).

    Parameters
    ----------
    datasets : list of Dataset
        Loaded datasets (``.kind`` and ``.frame``).
    column_law : str
        How the column's wall friction depends on velocity, see
        :data:`COLUMN_LAWS`.

    Returns
    -------
    list of str
        In the order K, friction parameters, noise terms.
    """
    frames = frames_by_kind(datasets)
    names = []
    # Under K_moves the column has its own K(V) (K_dyn, kappa); K is then the static one.
    k_scenes = {"stickslip", "static_janssen"} | (set() if column_law == "K_moves"
                                                 else {"column", "wall_stress"})
    if k_scenes & frames.keys():
        names.append("K")
    slider_names = []
    if "slider" in frames:
        f = frames["slider"]
        slider_names.append("mu_ref_slider")
        slider_names += ["b_slider"] if varies(f, "velocity_um_s") else []
        slider_names += ["c_rh_slider"] if varies(f, "rh_pct") else []
        slider_names.append("sigma_slider")
    if column_law != "own":
        missing = [n for n in ("column", "slider") if n not in frames]
        if missing or "b_slider" not in slider_names \
                or not varies(frames["column"], "velocity_um_s"):
            raise ValueError(f"column law {column_law!r} needs column and slider data, "
                             "each over several velocities")
    if {"column", "wall_stress"} & frames.keys():
        # column and wall-stress rows see one friction law (and one K)
        f = _law_rows(frames)
        names.append("mu_d_ref")
        if varies(f, "velocity_um_s"):
            names += {"own": ["b"], "shared": [], "K_moves": ["K_dyn", "kappa"],
                      "mu_differs": ["b_col"]}[column_law]
        # The column's humidity slope is the slider's when that is measured.
        if varies(f, "rh_pct") and not (column_law != "own"
                                         and "c_rh_slider" in slider_names):
            names.append("c_rh")
        if "column" in frames and "force_sd_N" not in frames["column"]:
            names.append("sigma_column")
        names += wall_stress_held(frames["wall_stress"]) if "wall_stress" in frames else []
    names += slider_names
    if "stickslip" in frames:
        names += stickslip_held(frames["stickslip"])
    if "slider_stickslip" in frames:
        names += slider_stickslip_held(datasets, frames["slider_stickslip"])
    if {"tripod", "static_janssen"} & frames.keys():
        names.append("mu_s_static")
    if "tripod" in frames:
        names.append("sigma_tilt")
    if "static_janssen" in frames:
        names += [] if "force_sd_N" in frames["static_janssen"] else ["sigma_static"]
    return names


def _law_start(frame, y, names, c):
    """Least-squares start of a linear friction law in log10 V and RH."""
    columns, keys = [np.ones(len(frame))], [names[0]]
    if len(names) > 1 and names[1] and varies(frame, "velocity_um_s"):
        columns.append(velocity_decades(frame["velocity_um_s"].to_numpy(), constants=c))
        keys.append(names[1])
    if len(names) > 2 and names[2] and varies(frame, "rh_pct"):
        columns.append(humidity_offset(frame["rh_pct"].to_numpy(), constants=c))
        keys.append(names[2])
    coef = least_squares(y, columns)
    return {} if coef is None else dict(zip(keys, map(float, coef), strict=True))


def _initial_values(frames, constants):
    """Data-driven starting points: the paper's inversion of each force, and
    least squares of the inverted ``K·µ`` on log10 V and RH."""
    c, init = constants, {}
    if "column" in frames:
        f = frames["column"]
        p = invert_janssen(f["force_N"], f["height_mm"] * 1e-3, direction=f["direction"],
                           constants=c)
        law = _law_start(f, p, ("p", "q_b", "q_rh"), c)
        init.update(law)
        init["q_bcol"] = law.get("q_b", 0.0)
    if "wall_stress" in frames:
        init.update(wall_stress_initial(frames["wall_stress"], c, init))
    if "slider" in frames:
        f = frames["slider"]
        init.update(_law_start(f, f["mu"].to_numpy(),
                               ("mu_ref_slider", "b_slider", "c_rh_slider"), c))
    if "stickslip" in frames:
        init.update(stickslip_initial(frames["stickslip"], c))
    if "slider_stickslip" in frames:
        init.update(slider_stickslip_initial(frames["slider_stickslip"]))
    if "static_janssen" in frames:
        f = frames["static_janssen"]
        p = invert_janssen(f["force_N"], f["height_mm"] * 1e-3, direction=f["direction"],
                           constants=c)
        if np.isfinite(p).any():
            init["p_static"] = float(np.nanmedian(p))
    if "tripod" in frames:
        init["mu_s_static"] = float(np.tan(np.radians(frames["tripod"]["tilt_deg"])).mean())
    return init


def column_product(*, K, mu_ref, decades, d_rh=0.0, b=0.0, c_rh=0.0, kappa=0.0,
                   k_decades=None):
    """The product ``K(V)·µ(V, RH)`` that the column's Janssen force sees.

    ``K·10^(κ·d_K)·(µ_ref + b·d + c_rh·ΔRH)`` with ``d = log10(V/V_ref)``,
    ``ΔRH = RH − RH_ref`` and ``d_K = log10(V/V_anchor)`` (``k_decades``, by
    default ``d``): the friction law of DESIGN.md §2 times a stress
    redirection coefficient that moves with velocity as a power law,
    K(V) = K·(V/V_anchor)^κ, in the ``K_moves`` law (κ = 0 otherwise), K
    being K(V_anchor). Which ``b`` and ``c_rh`` are used is the law's choice
    (:data:`COLUMN_LAWS`). NumPy or PyTensor, broadcasting.
    """
    k_decades = decades if k_decades is None else k_decades
    k_of_v = K * 10.0 ** (kappa * k_decades) if not _is_zero(kappa) else K
    return k_of_v * mu_dynamic_at(decades, d_rh, mu_ref=mu_ref, b=b, c_rh=c_rh)


def _is_zero(x) -> bool:
    return isinstance(x, (int, float)) and x == 0


def k_anchor_velocity(frame) -> float:
    """V_anchor [µm/s] of K_moves: the geometric mean of the column's velocities.

    K_dyn = K(V_anchor) carries the prior of K(V), so the prior sits where the
    column is measured and a change of V_ref (a reporting convention of the
    friction laws) does not move it. With the power law K(V) = K_dyn·(V/V_a)^κ
    moving the anchor by Δ decades only rescales K_dyn by 10^(κΔ)
    (:func:`_k_moves_product`).
    """
    v = frame["velocity_um_s"].dropna().to_numpy(float)
    return float(10 ** np.mean(np.log10(v))) if v.size else 1.0


#: Names that, fixed by ``--set``, send K_moves to its direct parameterisation.
_K_MOVES_DIRECT = ("K_dyn", "kappa", "mu_d_ref", "p")


def _k_moves_product(builder, anchor_rows, held, slider, decades, d_rh, c):
    """``(K(V), K(V)·µ(V, RH))`` of the column under K_moves, sampled in what the data
    identify (``anchor_rows``: the column's, whose velocities set V_a).

    The law: K(V) = K_dyn·(V/V_a)^κ times the slider's friction law with the
    column's own level, µ(V) = µ_a + b_slider·log10(V/V_a) + c·ΔRH (µ_a the
    column's friction at V_a, RH_ref). The Janssen force sees only
    p(V) = K(V)·µ(V), so with a free level the data fix (i) the product
    P_a = K_dyn·µ_a at the anchor and (ii) its log-slope there,
    s = d log10 p / d log10 V = κ + b_slider/(µ_a ln 10); K_dyn is left to
    the weak curvature of log p and to the priors. Sampling (K_dyn, µ_a, κ)
    put NUTS on the curved ridge ``κ = s − b·K_dyn/(P_a ln 10)`` (37
    divergences on the bundled files); here ``p_anchor`` = P_a and
    ``slope_anchor`` = s are sampled with K_dyn, and the same joint prior
    π(K_dyn)·π_µ(µ_a)·π_κ(κ) is written in those variables: the map
    (K_dyn, P_a, s) → (K_dyn, µ_a, κ) is triangular with Jacobian 1/K_dyn.

    Why a power law: the anchor V_a is a convention (the geometric mean of
    the column's velocities, :func:`k_anchor_velocity`). Re-anchoring by Δ
    decades maps K_dyn → K_dyn·10^(κΔ), µ_a → µ_a + b·Δ and leaves κ as it is:
    the family of p(V) is the same, its κ prior (on a relative slope) is the
    same, and only the wide K_dyn and µ priors are read at slightly moved
    points. A linear K(V) = K_dyn + κ·log10(V/V_a) with a prior on an
    absolute κ makes the relative slope κ/K_dyn depend on where K_dyn sits.
    The column level's prior (``mu_d_ref``'s) is on µ_a, at the anchor, so
    V_ref does not enter K_moves at all; ``mu_d_ref`` (at V_ref) is reported.
    """
    # PyMC at model build only: janssen check imports this module, builds none (pymc +1 s)
    import pymc as pm
    import pytensor
    import pytensor.tensor as pt

    v_anchor = k_anchor_velocity(anchor_rows) if "velocity_um_s" in anchor_rows \
        else c.v_ref_um_s
    anchor = pytensor.shared(float(velocity_decades(v_anchor, constants=c)),
                             name="k_anchor_decades")
    builder.shared["k_anchor_decades"] = anchor
    d_a = decades - anchor
    slope = slider["b"] if "b_slider" in held else 0.0
    k_static = builder.K
    builder.K = K = builder.plain("K_dyn")
    c_rh = 0.0
    if "c_rh" in held:
        c_rh = builder.times_k("c_rh") / K
    elif "c_rh_slider" in held:
        c_rh = slider["c_rh"]
    if any(n in builder.fixed for n in _K_MOVES_DIRECT):
        # A fixed level, product, K_dyn or κ: the plain parameterisation (no ridge left
        # to straighten once one of them is pinned).
        mu_ref = builder.times_k("mu_d_ref") / K
        kappa = builder.plain("kappa")
        builder.K = k_static
        return K * 10.0 ** (kappa * d_a), column_product(
            K=K, mu_ref=mu_ref, decades=decades, d_rh=d_rh, b=slope, c_rh=c_rh, kappa=kappa,
            k_decades=d_a)
    prior_mu = prior_for("mu_d_ref", builder.priors)
    prior_kappa = prior_for("kappa", builder.priors)
    builder.used_priors.update(mu_d_ref=prior_mu, kappa=prior_kappa)
    p0, q0 = builder.initial.get("p", 0.1), builder.initial.get("q_b", 0.0)
    a0 = float(anchor.get_value())
    start_p = max(p0 + q0 * a0, 1e-6)
    builder.initvals["slope_anchor"] = q0 / (start_p * math.log(10.0))
    builder.init_scales["slope_anchor"] = 0.05
    if builder.pooled("mu_d_ref"):
        mu_ref, mu_a = _k_moves_pooled_level(builder, start_p, slope * anchor)
    else:
        builder.initvals["p_anchor"] = start_p
        builder.init_scales["p_anchor"] = prior_mu.scale()
        p_a = pm.HalfFlat("p_anchor")
        mu_a = p_a / K
        # Joint prior of (K_dyn, µ_a, κ) in (K_dyn, P_a, s): π_µ(P_a/K_dyn)·π_κ(κ)/K_dyn.
        pm.Potential("prior_mu_d_ref", pm.logp(prior_mu.pymc_dist(), mu_a) - pt.log(K))
        mu_ref = pm.Deterministic("mu_d_ref", mu_a - slope * anchor)
        builder.reported += ["mu_d_ref", "p_anchor"]
    s = pm.Flat("slope_anchor")
    kappa = s - slope / (mu_a * math.log(10.0))
    pm.Potential("prior_kappa", pm.logp(prior_kappa.pymc_dist(), kappa))
    pm.Deterministic("kappa", kappa)
    builder.reported += ["kappa", "slope_anchor"]
    builder.K = k_static
    return K * 10.0 ** (kappa * d_a), column_product(
        K=K, mu_ref=mu_ref, decades=decades, d_rh=d_rh, b=slope, c_rh=c_rh, kappa=kappa,
        k_decades=d_a)


def _k_moves_pooled_level(builder, start, offset):
    """``(µ_ref at the column rows, µ_a of the population)`` of K_moves with a pooled
    column level (``--pool mu_d_ref``).

    Each run r has its level at the anchor, µ_a,r = z_r/K_dyn, drawn from the population
    (:func:`.pooling.declare_product` with K_dyn as the K: the population's product
    ``p_anchor_pop_mean`` = K_dyn·µ_a,pop, or every run centred, relative to the runs),
    and is reported at V_ref, µ_ref,r = µ_a,r − b_slider·log10(V_a/V_ref) (``offset``).
    ``slope_anchor`` is then the log-slope of the *population's* p(V) at the anchor,
    s = κ + b_slider/(µ_a,pop ln 10): the map (K_dyn, P_pop, s) → (K_dyn, µ_a,pop, κ) is
    the unpooled one (Jacobian 1/K_dyn, in the population prior), so κ's prior and the
    straightened ridge are those of one level. Sampling the runs with the unpooled
    scalar ``p_anchor`` instead, as this law did before, left the level unpooled.
    """
    # PyMC at model build only: janssen check imports this module, builds none (pymc +1 s)
    import pymc as pm

    if builder.pool.mode != "partial":
        raise ValueError("K_moves: a pooled column level needs a population "
                         "(no --compare under the gap laws)")
    builder.initial.setdefault("p_anchor", start)
    z = declare_product(builder, "mu_d_ref", "p_anchor", offset=offset)
    return z / builder.K - offset, pm.modelcontext(None)["mu_d_ref_pop_mean"] + offset


def _column_product(builder, f, held, slider, column_law, c, anchor_rows=None):
    """``(K(V), K(V)·µ(V, RH))`` of the rows ``f`` under ``column_law`` (declares the
    variables); ``anchor_rows`` (default ``f``) set K_moves' anchor velocity."""
    # A file without velocity (or RH) is at one velocity: the law's terms in it
    # vanish and mu_d_ref is the friction at that velocity (DESIGN.md §3).
    velocity = f["velocity_um_s"].fillna(c.v_ref_um_s).to_numpy() if "velocity_um_s" in f \
        else c.v_ref_um_s
    rh = f["rh_pct"].fillna(c.rh_ref_pct).to_numpy() if "rh_pct" in f else None
    decades = builder.covariate("velocity_decades_column", velocity_decades(velocity, constants=c))
    d_rh = builder.covariate("rh_offset_column", humidity_offset(rh, constants=c))
    if "K_dyn" in held:
        # K_moves: the column's own K(V); the static K (if any data hold it) apart.
        return _k_moves_product(builder, f if anchor_rows is None else anchor_rows, held,
                                slider, decades, d_rh, c)
    K = builder.K
    mu_ref = builder.times_k("mu_d_ref") / K
    slope, c_rh = 0.0, 0.0
    if "b" in held:
        slope = builder.times_k("b") / K
    elif "b_col" in held:
        slope = builder.times_k("b_col") / K
    elif column_law in ("shared", "K_moves") and "b_slider" in held:
        slope = slider["b"]
    if "c_rh" in held:
        c_rh = builder.times_k("c_rh") / K
    elif column_law != "own" and "c_rh_slider" in held:
        c_rh = slider["c_rh"]
    return K, column_product(K=K, mu_ref=mu_ref, decades=decades, d_rh=d_rh, b=slope,
                             c_rh=c_rh)


def _law_rows(frames):
    """The rows that see the column's friction law: the column's, then the wall
    stresses' (one frame; a column absent from one kind is NaN there)."""
    # pandas (+0.3–0.7 s): the frames exist only once a CSV is read (frames_by_kind)
    import pandas as pd

    return pd.concat([frames[k] for k in ("column", "wall_stress") if k in frames],
                     ignore_index=True)


def _rows(x, part, whole):
    """``x[part]`` of a per-row tensor; ``x`` itself where one value serves every row or
    the part is ``whole`` (a file of one kind: no slice in its graph)."""
    return x if np.ndim(x) == 0 or whole else x[part]


def _column_and_wall_stress(builder, frames, held, slider, column_law, c, observed):
    """The column's forces and the wall stresses, under one law ``K(V)``, ``p(V, RH)``."""
    rows = _law_rows(frames)
    n = len(frames["column"]) if "column" in frames else 0
    k_rows, p = _column_product(builder, rows, held, slider, column_law, c,
                                anchor_rows=frames.get("column", rows))
    if "column" in frames:
        f = frames["column"]
        _janssen_forces(builder, "obs_column", f, p=_rows(p, slice(0, n), n == len(rows)),
                        sigma_name="sigma_column", constants=c)
        observed["obs_column"] = f
    if "wall_stress" in frames:
        wall = slice(n, None)
        wall_stress_likelihood(builder, frames["wall_stress"], K=_rows(k_rows, wall, n == 0),
                               p=_rows(p, wall, n == 0), constants=c)
        observed["obs_wall_stress"] = frames["wall_stress"]


def _janssen_forces(builder, name, f, *, p, sigma_name, constants):
    """Likelihood of measured Janssen forces: ``log F ~ Normal(log F_ε(H; p), σ)``,
    with σ the per-point ``force_sd_N / force_N`` when given, else ``sigma_name``."""
    # PyMC at model build only: janssen check imports this module, builds none (pymc +1 s)
    import pymc as pm

    # The rows' heights, directions and stated scatter as data (Builder.covariate): files
    # of one shape then share one compiled graph, whatever their numbers.
    kind = name.removeprefix("obs_")
    # a pooled K: each run's K_r/K_pop (the products are K_pop·µ)
    p = p * k_run_factor(builder, kind)
    log_f = log_janssen_force(builder.covariate(f"{kind}_height_m",
                                                f["height_mm"].to_numpy() * 1e-3), p=p,
                              direction=builder.covariate(f"{kind}_direction",
                                                          f["direction"].to_numpy(float)),
                              constants=constants)
    sigma = builder.covariate(f"{kind}_rel_sd", (f["force_sd_N"] / f["force_N"]).to_numpy()) \
        if "force_sd_N" in f else builder.plain(sigma_name)
    pm.Normal(name, mu=log_f, sigma=sigma,
              observed=builder.observation(name, np.log(f["force_N"].to_numpy())))


def _slider_scene(builder, frames, held, observed, c) -> dict:
    """Likelihood of the slider rows: ``µ ~ Normal(µ_slider(V, RH), σ·µ_slider(V, RH))``;
    returns the slider's law ``{mu_ref, b, c_rh}`` (the gap laws give it to the column).

    The noise is relative (sd ∝ µ), as ``janssen simulate`` draws it and as every
    force likelihood here is: a friction force read off a force probe scatters in
    proportion to itself. Compared by PSIS-LOO on the bundled files (2 × 1000 draws,
    ``µ_ref``, ``b`` and one noise scale): relative beats absolute by Δelpd 3.0 ± 1.0
    on ``slider_rh40.csv`` and ties (0.0 ± 1.0) on ``slider_dry.csv``; absolute plus
    relative in quadrature gave no gain (−0.8 ± 0.4 against relative) and a funnel
    (divergences) where one of the two scales goes to zero.
    """
    # PyMC at model build only: janssen check imports this module, builds none (pymc +1 s)
    import pymc as pm
    import pytensor.tensor as pt

    f = frames["slider"]
    slider = {"mu_ref": builder.plain("mu_ref_slider"),
              "b": builder.plain("b_slider") if "b_slider" in held else 0.0,
              "c_rh": builder.plain("c_rh_slider") if "c_rh_slider" in held else 0.0}
    rh = f["rh_pct"].to_numpy() if "rh_pct" in f else None
    decades = velocity_decades(f["velocity_um_s"].to_numpy(), constants=c)
    mu = mu_dynamic_at(builder.covariate("velocity_decades_slider", decades),
                       builder.covariate("rh_offset_slider", humidity_offset(rh, constants=c)),
                       mu_ref=slider["mu_ref"], b=slider["b"], c_rh=slider["c_rh"])
    mu = mu * pt.ones(len(f))
    pm.Normal("obs_slider", mu=mu, sigma=builder.plain("sigma_slider") * pt.abs(mu),
              observed=builder.observation("obs_slider", f["mu"].to_numpy()))
    observed["obs_slider"] = f
    return slider


def _static_scene(builder, frames, observed, c):
    """Likelihood of the tripod angles and of the static Janssen forces (µs, K·µs)."""
    # PyMC at model build only: janssen check imports this module, builds none (pymc +1 s)
    import pymc as pm
    import pytensor.tensor as pt

    # K·µs only where static Janssen data involve K; a tripod alone sees µs.
    if "static_janssen" in frames:
        p_static = builder.times_k("mu_s_static")
        mu_static = (run_values_at(builder, "mu_s_static", "tripod")
                     if builder.pooled("mu_s_static") and "tripod" in frames
                     else p_static / builder.K)
    else:
        mu_static = builder.plain("mu_s_static")
    if "tripod" in frames:
        f = frames["tripod"]
        angle = pt.arctan(mu_static) * (180.0 / math.pi)
        pm.Normal("obs_tripod", mu=angle * pt.ones(len(f)), sigma=builder.plain("sigma_tilt"),
                  observed=builder.observation("obs_tripod", f["tilt_deg"].to_numpy()))
        observed["obs_tripod"] = f
    if "static_janssen" in frames:
        f = frames["static_janssen"]
        _janssen_forces(builder, "obs_static_janssen", f, p=p_static, sigma_name="sigma_static",
                        constants=c)
        observed["obs_static_janssen"] = f


def build_model(datasets, *, priors=None, fixed=None, constants: Constants = PAPER,
                column_law: str = "own", observed_as_data: bool = False,
                pool=(), pool_mode: str = "partial") -> ModelSpec:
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
    column_law : str
        How the column's wall friction relates to the slider's
        (:data:`COLUMN_LAWS`); the gap analysis fits each.
    observed_as_data : bool
        The observations as ``pm.Data`` (:meth:`.model_builder.Builder.observation`),
        so that the model, compiled once, fits any dataset of its design through
        ``pm.set_data`` (:mod:`janssen.inference.reuse`); else constants of the graph.
    pool : iterable of str
        Parameters with one value per run (``--pool``, :mod:`.pooling`).
    pool_mode : str
        ``"partial"`` (a population over the runs) or ``"none"`` (each run on the
        parameter's own prior; for ``--compare``).

    Returns
    -------
    ModelSpec
    """
    # PyMC at model build only: janssen check imports this module, builds none (pymc +1 s)
    import pymc as pm

    # The K-prior rule (K counted once), then the user's priors over it.
    priors = {**k_prior_defaults(ds.kind for ds in datasets), **dict(priors or {})}
    fixed = dict(fixed or {})
    frames = frames_by_kind(datasets)
    held = held_parameters(datasets, column_law=column_law)
    unknown = set(fixed) - set(held) - set(fixable_products(datasets, held))
    if unknown:
        raise ValueError(f"--set {', '.join(sorted(unknown))}: not a parameter of this "
                         f"model (it holds {', '.join(held)})")
    plan = _pool_plan(datasets, pool, held, fixed, column_law, frames, constants)
    init = _initial_values(frames, constants)
    builder = Builder(priors=priors, fixed=fixed, initial=init, constants=constants,
                      observed_as_data=observed_as_data,
                      pool=plan.with_mode(pool_mode) if plan else None)
    observed = {}
    c = constants
    with pm.Model() as model:
        if "K" in held:
            builder.K = builder.plain("K")
        slider = _slider_scene(builder, frames, held, observed, c) if "slider" in frames \
            else {}
        if {"column", "wall_stress"} & frames.keys():
            _column_and_wall_stress(builder, frames, held, slider, column_law, c, observed)
        if "stickslip" in frames:
            column_stickslip(builder, frames["stickslip"], held, c, observed)
        if "slider_stickslip" in frames:
            slider_stickslip(builder, datasets, held, observed)
        if {"tripod", "static_janssen"} & frames.keys():
            _static_scene(builder, frames, observed, c)

    return ModelSpec(model=model, parameters=builder.reported, fixed=fixed,
                     priors=builder.used_priors,
                     scenes=sorted({ds.scene for ds in datasets}), observed=observed,
                     constants=constants, initvals=builder.initvals,
                     init_scales=builder.init_scales, shared=builder.shared,
                     pool=builder.pool)


def _pool_plan(datasets, pool, held, fixed, column_law, frames, constants):
    """The :class:`~.pooling.RunPlan` of ``pool`` (None if empty), its levels centred
    where the data pin them (:mod:`.pool_centring`); ValueError: a refusal."""
    if pool and column_law == "K_moves" and "K" in pool:
        raise ValueError("--pool K: not under K_moves (the column's K is K_dyn)")
    # a parameter whose product is fixed is fixed too
    fixed_names = {*fixed, *(n for n, prod in PRODUCTS.items() if prod in fixed)}
    plan = plan_pooling(datasets, tuple(pool or ()), held, fixed=fixed_names,
                        products=tuple(PRODUCTS))
    return plan and centred_where_pinned(plan, frames, constants)


def default_prior_table(names, kinds=()):
    """``[(name, prior, rationale)]`` for ``janssen check`` (the K-prior rule applied)."""
    defaults = {**DEFAULT_PRIORS, **k_prior_defaults(kinds)}
    return [(n, defaults.get(n), RATIONALE.get(n, "")) for n in names]

