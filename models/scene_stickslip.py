"""The stick-slip scenes: a column that sticks and slips, and a slider on a spring.

Column stick-slip (DESIGN.md §2, the paper's eqs. 2–3). After a slip the force
on the piston is ``F_min``; it rises as ``F_min + kVt`` until it meets the
strength ``S(t) = F₊₁(H; K µs(t))``, ``µs(t) = µs0 + βs·log10(t / 1 s)``. The
paper measures ``F_min`` and finds it constant ("no noticeable variation with
velocity"), so ``F_min`` is a *fitted level*, not a covariate::

    F_min(V) = f_min + f_min_slope · log10(V / V_ref)          [N]

with ``f_min`` the level at ``V_ref`` (1 µm/s by default, the friction laws'
reference) and ``f_min_slope`` [N per decade] held only when the stick-slip rows
span two velocities or more, so that the data can test it against zero. The
``F_min`` a file gives on its stick-slip rows are observations of that level,
``force_min_N ~ Normal(F_min(V), sigma_f_min)`` (absolute noise [N]), and each
row's stick time is solved from the modelled level. Rows recorded as steady need
no ``F_min`` (there is no slip to start from); one they carry is ignored. When
every stick-slip row gives the same ``F_min`` (a design value copied through, a
single row) the data hold no scatter to estimate a noise from and a free noise
scale would have an improper posterior (``σ^-(n-1)`` at ``σ → 0``): the level is
then taken as known, that value (``f_min`` in the model's ``fixed``), and no
``f_min_slope`` or ``sigma_f_min`` is held.

Humidity. ``µs0`` and ``βs`` both move with RH (the paper: aging strongly
humidity-dependent, ΔF against RH at 50 nm/s)::

    µs0(RH) = µs0 + c_rh_s · (RH − RH_ref)
    βs(RH)  = βs  + c_rh_beta_s · (RH − RH_ref)

``c_rh_s`` is held when the rows span RH, ``c_rh_beta_s`` when the stick-slip
rows do and ``βs`` is held (two velocities: at one velocity a change of βs with
RH cannot be told from one of µs0). Both enter as products with K (``q_rh_s``,
``q_rh_beta_s``), as ``µs0`` and ``βs`` do.

Likelihood of the column rows: one generative model, the one ``janssen simulate
stickslip --noise σ`` draws. Each row's strength is scattered, ``S(t) e^ε`` with ``ε
~ Normal(0, σ)`` (``sigma_stickslip``, or per row the stated relative sd
``force_max_sd_N / F_max``); the loading ``F_min(V) + kVt`` from the level slips at
the larger root of ``S(t) e^ε − F_min(V) − kVt``; a row whose strength never catches
its load slides steadily. So:

- stick-slip rows: given the level, ``t = (F_max − F_min(V))/(kV)`` and ``ε = log
  F_max − log S(t)`` are explicit: ``log F_max ~ Normal(log S(t), σ)`` times the
  change of variables ``dε/d log F_max = 1 − α_D F_max/(F_max − F_min)``
  (:func:`.stick.column_log_jacobian`; ``α_D = d ln S/d ln t``), and no root is solved;
- their ``F_min``: ``Normal(F_min(V), sigma_f_min)``;
- steady rows: ``log Φ(ε_min / σ)``, the probability that the scatter stays below the
  threshold of sticking ``ε_min = min_t [log(F_min(V) + kVt) − log S(t)]``
  (:func:`.stick_ops.strength_margin_tensor`).

The stick-slip rows' density integrates to ``1 − Φ(ε_min/σ)``: the two parts are one
distribution over (regime, F_max) (``tests/models/test_column_stickslip.py`` checks it
against ``simulate``'s draws). The F_min noise ``sigma_f_min`` is the observation's, not
the loading's: the loading starts from the level, in the model as in ``simulate``.
(Before, the steady rows had ``Φ(−max g/(σ F_min))``, the ``F_max`` noise read as a
strength scatter, while ``simulate`` decided each row's regime at ``ε = 0``: a term
without a generative counterpart, ``log Φ ≈ −0.3`` to ``−0.6`` per steady row at the
truth, that pulled V_c down.)

Slider on a spring (strength ``F_N µs(t)``, each file's ``k`` and ``F_N``). Here
each row keeps its own ``F_min`` as the start of its loading
(:func:`slider_loading_start`): a record reduced to cycles
(:mod:`janssen.inference.events`) reads each cycle's start off the trace, with a
sensor noise far below the cycle-to-cycle scatter of ``F_max``, and the starts
really differ from cycle to cycle (the slip's overshoot sets them). A loading that
starts higher reaches the strength sooner, so the spread of the starts is
information on βs that a common level would throw away; the paper's "F_min
constant" is a statement about the column. With ``F_min`` and ``F_max`` both
observed, each cycle's stick time is too, and the slider's cycle-to-cycle
scatter is put on the strength at that time (:func:`slider_stickslip`): the
slider's likelihood solves no root, where the column's (its ``F_min`` a fitted
level, its stick times unobserved) solves one per row.
"""

import math
import re
from pathlib import Path

import numpy as np

from .friction import (
    aging_exponent_of_product,
    aging_rate_at,
    force_min_at,
    humidity_law_at,
    humidity_offset,
    velocity_decades,
)
from .janssen import invert_janssen
from .model_builder import ar1_level, least_squares, mirrored, varies
from .pooling import declare_ar1_level
from .priors import prior_for
from .stick import (
    JACOBIAN_FLOOR,
    column_log_jacobian,
    log_strength,
    slider_log_jacobian,
    slider_log_strength,
    slider_peak_gap,
)

__all__ = ["MIN_AR_CYCLES", "DEFAULT_HEIGHT_M", "stick_slip_mask", "known_force_min",
           "force_min_anchor_velocity", "stickslip_held", "slider_stickslip_held",
           "stickslip_initial", "slider_stickslip_initial", "column_stickslip",
           "slider_stickslip", "slider_loading_start", "slider_stick_times", "previous_cycle",
           "record_names"]

#: Fewest cycles of one record in time order for the slider's AR(1) scatter.
MIN_AR_CYCLES = 10

#: Column height when a stick-slip file gives none: 380 g of beads, H = 4.3 R.
DEFAULT_HEIGHT_M = 0.077


def stick_slip_mask(frame) -> np.ndarray:
    """Rows that stick and slip: not recorded as steady, with a ``force_max_N``."""
    steady = frame["regime"].eq("steady").to_numpy() if "regime" in frame else False
    return ~steady & frame["force_max_N"].notna().to_numpy()


def known_force_min(frame):
    """The one ``F_min`` of every stick-slip row when they all give the same value, else
    None (then ``F_min`` is a fitted level; see the module docstring)."""
    if "force_min_N" not in frame:
        return None
    values = frame.loc[stick_slip_mask(frame), "force_min_N"].dropna()
    return float(values.iloc[0]) if len(values) and values.nunique() == 1 else None


def force_min_anchor_velocity(frame) -> float:
    """Where the ``F_min`` level is sampled [µm/s]: the geometric mean of the stick-slip
    rows' velocities, where level and slope are nearly uncorrelated (the reported
    ``f_min`` is the level at ``V_ref``; the prior is on it)."""
    v = frame.loc[stick_slip_mask(frame), "velocity_um_s"].to_numpy(float)
    return float(10 ** np.mean(np.log10(v))) if v.size else 1.0


def stickslip_held(frame) -> list:
    """Parameters of the column stick-slip rows of ``frame`` (friction, level, noise)."""
    stick = frame[stick_slip_mask(frame)]
    names = ["mu_s0"]
    names += ["beta_s"] if stick["velocity_um_s"].nunique() > 1 else []
    names += ["c_rh_s"] if varies(frame, "rh_pct") else []
    names += ["c_rh_beta_s"] if "beta_s" in names and varies(stick, "rh_pct") else []
    if known_force_min(frame) is None:
        names.append("f_min")
        names += ["f_min_slope"] if stick["velocity_um_s"].nunique() > 1 else []
    names += [] if "force_max_sd_N" in stick and len(stick) else ["sigma_stickslip"]
    if known_force_min(frame) is None and len(stick):
        names.append("sigma_f_min")
    return names


def slider_stickslip_held(datasets, frame, min_cycles=MIN_AR_CYCLES) -> list:
    """Parameters of the slider-on-a-spring rows (``frame``: every such file's rows)."""
    f = frame[stick_slip_mask(frame)]
    names = ["mu_s0_slider"]
    # βs is seen through the spread of the stick times: different V·k, or different
    # F_min (a record's cycles start from different forces).
    names += ["beta_s_slider"] if len(f) > 1 and (
        (f["velocity_um_s"] * f["stiffness_N_m"]).nunique() > 1
        or f["force_min_N"].nunique() > 1) else []
    names += [] if "force_max_sd_N" in f else ["sigma_slider_stickslip"]
    # A record's cycles in time order (reduced from a trace): F_max wanders from
    # cycle to cycle (the track's strength varies along it), an AR(1) scatter.
    cycles = [len(ds.frame) for ds in datasets
              if ds.kind == "slider_stickslip" and "cycle" in ds.frame]
    if "sigma_slider_stickslip" in names and max(cycles, default=0) >= min_cycles:
        names.append("rho_slider_stickslip")
    return names


def _decades(frame, constants):
    return velocity_decades(frame["velocity_um_s"].to_numpy(float), constants=constants)


def stickslip_initial(frame, constants) -> dict:
    """Data-driven starts: the paper's inversion ``K·µs(t_stick)`` regressed on log10 t,
    and least squares of the observed ``F_min`` on log10 V."""
    c, init = constants, {}
    f = frame[stick_slip_mask(frame)]
    if not len(f):  # steady rows only: the priors' centres
        return init
    h = f["height_mm"] * 1e-3 if "height_mm" in f else DEFAULT_HEIGHT_M
    kmu = invert_janssen(f["force_max_N"], h, constants=c)
    fmin, fmax = f["force_min_N"].to_numpy(float), f["force_max_N"].to_numpy(float)
    rise = fmax - fmin
    t = rise / (c.stiffness_N_m * f["velocity_um_s"].to_numpy(float) * 1e-6)
    coef = least_squares(kmu, [np.ones(len(t)), np.log10(np.where(t > 0, t, np.nan))])
    if coef is not None:
        init["p_s0"], init["q_s"] = float(coef[0]), float(max(coef[1], 1e-4))
    d = _decades(f, c)
    line = least_squares(fmin, [np.ones(len(d)), d]) if np.ptp(d) > 0 else None
    level, slope = (float(line[0]), float(line[1])) if line is not None else \
        (float(np.mean(fmin)), 0.0)
    # The likelihood reads each row's stick time from the level, t = (F_max − F_min(V))/(kV):
    # a level at or above a row's F_max has no density. A least-squares level can sit
    # there where F_min scatters as much as F_max does (a slider record read as a column:
    # its cycles' F_min vary across its F_max), so the start is put below every F_max by
    # half the rows' median rise.
    clearance = fmax - (level + slope * d)
    if clearance.min() <= 0:
        margin = 0.5 * float(np.median(rise[rise > 0])) if np.any(rise > 0) else \
            0.05 * float(np.min(fmax))
        level += clearance.min() - margin
    residual = fmin - level - slope * d
    init.update(f_min=level, f_min_slope=slope,
                sigma_f_min=max(float(np.std(residual)), 1e-3 * abs(level)))
    if "q_s" in init:
        init["q_s"] = _on_the_slip_branch(init, f, h, level + slope * d, c)
    return init


#: Smallest change of variables ``dε/d log F_max`` a start leaves any stick-slip row.
START_MIN_JACOBIAN = 0.05


def _on_the_slip_branch(init, f, h, start_level, constants):
    """The start of ``K·βs``, halved until every row is on its slip branch at the
    start level with ``dε/d log F_max ≥`` :data:`START_MIN_JACOBIAN`
    (:func:`~.stick.column_log_jacobian`; rows near the transition, ``F_max`` a few
    per cent above ``F_min``, are the ones a regression's slope can put off it)."""
    fmax = f["force_max_N"].to_numpy(float)
    rise = fmax - start_level
    if not np.all(rise > 0):  # the level's start is moved by the fit; nothing to bound
        return init["q_s"]
    t = rise / (constants.stiffness_N_m * f["velocity_um_s"].to_numpy(float) * 1e-6)
    q = init["q_s"]
    for _ in range(40):
        log_j = column_log_jacobian(t, fmax / rise, height_m=np.asarray(h, float),
                                    p_s0=init["p_s0"], q_s=q, constants=constants)
        if np.min(log_j) >= math.log(START_MIN_JACOBIAN):
            break
        q *= 0.5
    return float(q)


def slider_stickslip_initial(frame) -> dict:
    """Start of the slider's µs0 (the median ``F_max / F_N``) and βs (0.01, or less
    where the rows' slip branch asks for less)."""
    f = frame[stick_slip_mask(frame)]
    # The paper's inversion for a slider: µs(t) = F_max / F_N at t = ΔF / (kV).
    fmax = f["force_max_N"].to_numpy()
    mu0 = float(np.median(fmax / f["normal_load_N"].to_numpy()))
    # Not a regression of µ on log10 t: t = ΔF/(kV) holds F_max itself, so that slope
    # is biased upwards (0.06 per decade on the k = 168 record, where the posterior
    # is near 0.002). The start must lie on every row's slip branch, where the
    # likelihood's Jacobian is finite (stick.slider_log_jacobian): βs r < ln10 µs(t)
    # with r = F_max/ΔF, i.e. βs (r − ln10 log10 t) < ln10 µs0. A quarter of the
    # largest such βs leaves room for the chains' jitter of the start.
    rise = fmax - slider_loading_start(f)
    with np.errstate(divide="ignore", invalid="ignore"):
        denominator = fmax / rise - math.log(10) * np.log10(slider_stick_times(f))
        limits = math.log(10) * mu0 / denominator[(rise > 0) & (denominator > 0)]
    beta = min(0.01, 0.25 * float(limits.min())) if limits.size else 0.01
    return {"mu_s0_slider": mu0, "beta_s_slider": beta}


# --------------------------------------------------------------------------- column


def _force_min_level(builder, frame, held, stick, constants):
    """``F_min(V)`` of every row [N] (declares ``f_min``, ``f_min_slope``).

    With both free, the sampled variables are the level at the anchor
    (:func:`force_min_anchor_velocity`) and the slope: ``f_min = f_min_anchor −
    f_min_slope · log10(V_anchor / V_ref)`` is a shift of unit Jacobian, the prior
    stays the one of ``f_min`` (at V_ref), and the two sampled variables are nearly
    uncorrelated. Why the prior at V_ref and not at the anchor: ``f_min`` is the
    reported, user-facing number (``--prior f_min=...``). Moving V_ref by Δ decades
    moves the prior's argument by ``f_min_slope · Δ``, ~0.1 N for a slope the data
    allow, against a prior sd of 5 N: the fit does not feel it.
    """
    # PyMC at model build only: janssen check imports this module, builds none (pymc +1 s)
    import pymc as pm

    known = known_force_min(frame)
    if known is not None:
        builder.fixed["f_min"] = known
        return known * np.ones(len(frame))
    if "f_min_slope" not in held:
        level = builder.plain("f_min")
        if "f_min" in builder.initvals:
            # the chains' starts jittered on the data's scale, not the prior's (5 N): a
            # level above a row's F_max has no density (column_stickslip), and forces of
            # 0.1 N (a spring slider) would be thrown past it
            builder.init_scales["f_min"] = max(builder.initial.get("sigma_f_min", 0.0),
                                               1e-3 * abs(builder.initvals["f_min"]))
        return level * np.ones(len(frame))
    decades = builder.covariate("velocity_decades_stickslip", _decades(frame, constants))
    if "f_min" in builder.fixed or "f_min_slope" in builder.fixed:
        return force_min_at(decades, f_min=builder.plain("f_min"),
                            f_min_slope=builder.plain("f_min_slope"))

    first = len(builder.reported)
    slope = builder.plain("f_min_slope")
    d_anchor = float(velocity_decades(force_min_anchor_velocity(frame), constants=constants))
    prior = prior_for("f_min", builder.priors)
    builder.used_priors["f_min"] = prior
    start = builder.initial.get("f_min", prior.center())
    builder.initvals["f_min_anchor"] = start + builder.initial.get("f_min_slope", 0.0) * d_anchor
    builder.init_scales["f_min_anchor"] = max(builder.initial.get("sigma_f_min", 0.0),
                                              1e-3 * abs(start))
    anchor = pm.Flat("f_min_anchor")
    # The anchor follows the rows that stick, an outcome (see column_stickslip): data.
    level = pm.Deterministic("f_min", anchor - slope * pm.Data("f_min_anchor_decades",
                                                               d_anchor))
    pm.Potential("prior_f_min", pm.logp(prior.pymc_dist(), level))
    builder.reported.insert(first, "f_min")
    return force_min_at(decades, f_min=level, f_min_slope=slope)


def _aging_products(builder, frame, held, constants):
    """``K·µs0(RH)`` and ``K·βs(RH)`` of every row (declares them and their RH slopes)."""
    # PyTensor at model build only (pytensor.tensor +0.2 s): janssen check builds none
    import pytensor.tensor as pt

    n = len(frame)
    rh = frame["rh_pct"].to_numpy(float) if "rh_pct" in frame else None
    p_s0 = builder.times_k("mu_s0")
    if {"c_rh_s", "c_rh_beta_s"} & set(held):
        d_rh = builder.covariate("rh_offset_stickslip", humidity_offset(rh, constants=constants))
    if "c_rh_s" in held:
        p_s0 = humidity_law_at(d_rh, value=p_s0, c_rh=builder.times_k("c_rh_s"))
    q_ref = builder.times_k("beta_s") if "beta_s" in held else 0.0
    q_s = q_ref
    if "c_rh_beta_s" in held:
        # βs(RH) ≥ 0: a row the slope would give negative aging has none (the data keep
        # every row's βs positive; the clip only guards the solver during warm-up).
        q_s = aging_rate_at(d_rh, value=q_ref, c_rh=builder.times_k("c_rh_beta_s"))
    return p_s0 * pt.ones(n), q_s * pt.ones(n), q_ref


def column_stickslip(builder, frame, held, constants, observed):
    """Likelihood of the column stick-slip rows of ``frame`` (see the module docstring).

    One generative model, the one ``janssen simulate stickslip --noise`` draws: each
    row's strength is ``S(t) e^ε``, ``ε ~ Normal(0, σ)``, and the loading ``F_min(V) +
    kVt`` from the fitted level slips where it reaches it (the larger root of ``g``,
    eqs. 2–3); a row whose strength never catches its load (``ε < ε_min``) slides
    steadily. Given the level, a stick-slip row's ``F_max`` fixes its stick time ``t =
    (F_max − F_min(V))/(kV)`` and its ``ε = log F_max − log S(t)``, so ``log F_max ~
    Normal(log S(t), σ)`` times the change of variables ``dε/d log F_max``
    (:func:`~.stick.column_log_jacobian`, a ``pm.Potential`` ``stickslip_jacobian``):
    no root is solved. A row whose ``F_max`` is not above the level has density 0
    (−∞, never a NaN); at a row's tangency (``J → 0``) the log Jacobian is continued
    below :data:`~.stick.JACOBIAN_FLOOR` (a smooth wall in place of a cliff). A steady
    row adds ``log Φ(ε_min/σ)``, the
    probability that ``ε`` stays below its threshold of sticking
    (:func:`~.stick_ops.strength_margin_tensor`).
    """
    # PyMC, PyTensor and the Ops (which import PyTensor) at model build only: janssen
    # check imports this module and builds none (pymc +1 s, pytensor.tensor +0.2 s)
    import pymc as pm
    import pytensor.tensor as pt

    from .stick_ops import strength_margin_tensor

    c, f = constants, frame
    h = f["height_mm"].to_numpy() * 1e-3 if "height_mm" in f else np.full(len(f),
                                                                          DEFAULT_HEIGHT_M)
    p_s0, q_s, q_ref = _aging_products(builder, f, held, c)
    if "beta_s" in held:
        pm.Deterministic("alpha", aging_exponent_of_product(h.mean(), q_ref, c.radius_m))
    stick = stick_slip_mask(f)
    level = _force_min_level(builder, f, held, stick, c)
    sigma = builder.plain("sigma_stickslip") if "sigma_stickslip" in held else None
    sigma_f = builder.plain("sigma_f_min") if "sigma_f_min" in held else 0.0
    v = f["velocity_um_s"].to_numpy()
    load_rate = c.stiffness_N_m * v * 1e-6
    # Which rows stick is an outcome, not the design: simulated datasets of one design
    # (SBC) stick on different rows. So the rows of each branch are data (pm.Data, of
    # no fixed length), taken from the design's arrays in the graph: the models of one
    # design are one compiled model, whatever rows stick (inference/reuse.py).
    if stick.any():
        rows = pm.Data("rows_stickslip", np.flatnonzero(stick))
        level_rows = _take(level, rows)
        obs = f["force_max_N"].to_numpy()[stick]
        # The observations as data (of no fixed length, as the rows): a fresh build is
        # then the compiled model's graph exactly, and samples what it samples
        fmax = _data_or_constant("force_max_stickslip", obs)
        rise = fmax - level_rows
        loads = rise > 0
        safe_rise = pt.switch(loads, rise, 1.0)  # no log of t ≤ 0 on the −∞ branch
        t = safe_rise / _take(load_rate, rows)
        strength_at = dict(height_m=_take(h, rows), p_s0=_take(p_s0, rows),
                           q_s=_take(q_s, rows), constants=c)
        s = _data_or_constant("rel_sd_stickslip", f["force_max_sd_N"].to_numpy()[stick] / obs) \
            if sigma is None else sigma
        pm.Normal("obs_stickslip", mu=log_strength(t, **strength_at), sigma=s,
                  shape=rows.shape, observed=_data_or_constant("log_force_max", np.log(obs)))
        jacobian = column_log_jacobian(t, fmax / safe_rise, floor=JACOBIAN_FLOOR,
                                       **strength_at)
        pm.Potential("stickslip_jacobian", pt.switch(loads, jacobian, -np.inf).sum())
        # The paper's inversion of each row's F_max, data and not a constant of the graph
        # (pm.Data): models of one design with other observations are then one compiled
        # model (inference/reuse.py swaps the data in).
        kmu_inverted = _data_or_constant("kmu_inverted", invert_janssen(obs, h[stick],
                                                                        constants=c))
        pm.Deterministic("mu_s_inverted", kmu_inverted / builder.K)
        observed["obs_stickslip"] = f[stick].assign(height_m=h[stick])
        if "sigma_f_min" in held:
            pm.Normal("obs_force_min", mu=level_rows, sigma=sigma_f, shape=rows.shape,
                      observed=_data_or_constant("force_min", f["force_min_N"].to_numpy(
                          float)[stick]))
            observed["obs_force_min"] = f[stick]
    if (~stick).any():
        rows = pm.Data("rows_steady", np.flatnonzero(~stick))
        # ε_min ≤ the log of F_min(V)/S(t → 0): finite for a positive level; a draw
        # with the level at or below 0 (outside its prior's support) gets the guard's
        eps_min = strength_margin_tensor(
            velocity_um_s=_take(v, rows), force_min_N=pt.maximum(_take(level, rows), 1e-12),
            height_m=_take(h, rows), p_s0=_take(p_s0, rows),
            q_s=pt.maximum(_take(q_s, rows), 0.0), constants=c)
        # The strength's relative scatter: σ, or the stick-slip rows' stated one.
        rel = sigma if sigma is not None else _data_or_constant("rel_sd_steady", float(
            np.median(f["force_max_sd_N"].to_numpy()[stick] / f["force_max_N"].to_numpy()[stick])))
        pm.Potential("steady_rows", pm.logcdf(pm.Normal.dist(0.0, 1.0), eps_min / rel).sum())
        observed["steady_rows"] = f[~stick].assign(height_m=h[~stick])


def _take(values, rows):
    """``values[rows]``: a design's per-row array (or tensor) at the rows of a branch."""
    # PyTensor at model build only (see column_stickslip)
    import pytensor.tensor as pt

    return pt.as_tensor_variable(values)[rows]


def _data_or_constant(name, values):
    """``values`` as model data (``pm.Data``, swapped in when a compiled model is reused),
    or as a constant where they hold a NaN, which ``pm.Data`` refuses (the inversion of an
    ``F_max`` no ``K·µ`` gives: a spring-slider record fitted as a column); such a model
    is not reused."""
    # PyMC, PyTensor at model build only (see column_stickslip)
    import pymc as pm
    import pytensor.tensor as pt

    finite = np.isfinite(values).all()
    return pm.Data(name, values) if finite else pt.as_tensor(np.asarray(values, float))


# --------------------------------------------------------------------------- slider


def slider_stickslip(builder, datasets, held, observed):
    """Likelihood of slider stick-slip rows (strength ``F_N µs(t)``, per-file ``k``, ``F_N``).

    The scatter is the strength's, from cycle to cycle: a cycle's strength is
    ``F_N µs(t) e^ε`` and it slips where the load ``F_min + kVt`` reaches it.
    With the observed ``F_max`` and ``F_min`` the stick time ``t_i = (F_max −
    F_min)/(kV)`` is known, so on stick-slip rows ``log F_max ~ Normal(m_i, σ)``
    with ``m_i = log(F_N µs(t_i))``, times the change of variables from ``ε`` to
    ``log F_max`` (:func:`~.stick.slider_log_jacobian`, a ``pm.Potential``
    ``slider_stickslip_jacobian``): no root is solved. (Scatter on ``F_max``
    around the root of ``g`` instead made the likelihood's slope in µs0 spike at
    the cycles near their tangency, and NUTS mix poorly on the real k = 168
    record: min bulk ESS 51–303 over four seeds.) The steady rows add
    ``log Φ(−max g / (σ S*))``, the chance that the strength stays below the
    load (``S*`` the peak strength; to first order in ``ε`` the strength
    scatter's ``Φ(ε_min / σ)``; a steady row without ``F_min`` starts from the
    median ``F_min`` of the stick-slip rows), and for each file the model's
    ``F_max`` at its median ``F_min`` (``force_max_N_pred_<file>``, the root at
    ``ε = 0``).
    With ``rho_slider_stickslip`` (a record's cycles in time order) ``ε`` is
    AR(1) from cycle to cycle: a row with a previous cycle ``j`` has the
    conditional ``Normal(m_i + ρ (y_j − m_j), σ)`` (``y`` the observed ``log
    F_max``, so ``y_j − m_j = ε_j``; ``σ`` is then the innovation scale, and a
    record's first cycle has the stationary ``σ / √(1 − ρ²)``), so that the
    uncertainty of ``µs0`` counts the cycles' correlation; a steady row (no
    ``F_max``, so no ``ε`` observed next to it) has that stationary scale too.
    """
    # pandas, PyMC, PyTensor and the Ops at model build only: the models package stays
    # NumPy-only on import (pandas +0.3 s, pymc +1 s), janssen check builds none
    import pandas as pd
    import pymc as pm
    import pytensor.tensor as pt

    from .stick_ops import slider_continued_stick_time_tensor

    files = [ds for ds in datasets if ds.kind == "slider_stickslip"]
    f = pd.concat([ds.frame.assign(record=i) for i, ds in enumerate(files)],
                  ignore_index=True)
    rho = builder.plain("rho_slider_stickslip") if "rho_slider_stickslip" in held else None
    if builder.pooled("mu_s0_slider"):
        # one level per run (--pool): a vector over the rows of f, files in order
        mu0 = (declare_ar1_level(builder, "mu_s0_slider", rho) if rho is not None
               else builder.plain("mu_s0_slider"))
    else:
        mu0 = (ar1_level(builder, "mu_s0_slider", rho) if rho is not None
               else builder.plain("mu_s0_slider"))

    def mu0_at(rows):
        """µs0 at ``rows`` (a boolean mask of f): the shared scalar, or the runs'."""
        return mu0[rows] if getattr(mu0, "ndim", 0) else mu0 * pt.ones(int(rows.sum()))
    beta = mirrored(builder, "beta_s_slider") if "beta_s_slider" in held else 0.0
    sigma = builder.plain("sigma_slider_stickslip") if "sigma_slider_stickslip" in held else None
    stick = stick_slip_mask(f)
    v, k, fn = (f[c].to_numpy() for c in ("velocity_um_s", "stiffness_N_m", "normal_load_N"))
    fmin = slider_loading_start(f)
    if stick.any():
        fmin = np.where(np.isnan(fmin), np.median(fmin[stick]), fmin)
    elif np.isnan(fmin).any():
        raise ValueError("slider stick-slip rows: every row is steady and one has no "
                         "force_min_N to start its loading from")

    def force_max(rows, start):
        ones = pt.ones(int(rows.sum()))
        t, _ = slider_continued_stick_time_tensor(
            velocity_um_s=v[rows], force_min_N=start, stiffness_N_m=k[rows],
            normal_load_N=fn[rows], mu_s0=mu0_at(rows), beta_s=beta * ones)
        return start + k[rows] * v[rows] * 1e-6 * t

    if stick.any():
        obs = f["force_max_N"].to_numpy()[stick]
        rise = obs - fmin[stick]
        if not np.all(rise > 0):
            i = int(np.flatnonzero(~(rise > 0))[0])
            raise ValueError(f"slider stick-slip rows: a cycle whose force_max_N "
                             f"({obs[i]:.6g} N) is not above its force_min_N "
                             f"({fmin[stick][i]:.6g} N) has no stick time")
        s = (f["force_max_sd_N"].to_numpy()[stick] / obs) if sigma is None else sigma
        # Values computed from the observations, as model data: a reused compiled model
        # (inference/reuse.py) swaps them in with the observations.
        t_obs = _data_or_constant("slider_stick_time_s", slider_stick_times(f[stick]))
        ratio = _data_or_constant("slider_force_ratio", obs / rise)
        m = slider_log_strength(t_obs, normal_load_N=fn[stick], mu_s0=mu0_at(stick),
                                beta_s=beta)
        y = np.log(obs)
        if "beta_s_slider" in held:
            pm.Potential("slider_stickslip_jacobian",
                         slider_log_jacobian(t_obs, ratio, mu_s0=mu0_at(stick),
                                             beta_s=beta).sum())
        if rho is not None:
            prev = previous_cycle(f[stick].reset_index(drop=True))
            has = prev >= 0
            m = m + pt.switch(has, rho * (y[np.maximum(prev, 0)] - m[np.maximum(prev, 0)]), 0.0)
            # σ is sampled as the innovation scale (its prior on it): the stationary
            # scale σ/√(1 − ρ²) of a record's first cycle then follows ρ. Sampling the
            # stationary scale instead put NUTS in a funnel as ρ → 1 (19 divergences,
            # ESS 40 on the k = 168 record).
            s = s * pt.switch(has, 1.0, 1.0 / pt.sqrt(1.0 - rho**2))
        pm.Normal("obs_slider_stickslip", mu=m, sigma=s,
                  observed=builder.observation("obs_slider_stickslip", y))
        observed["obs_slider_stickslip"] = f[stick]
        first = f[stick].groupby("record").head(1).index.to_numpy()
        medians = f[stick].groupby("record")["force_min_N"].median().to_numpy()
        rows = np.zeros(len(f), bool)
        rows[first] = True
        predicted = force_max(rows, medians)  # rows and medians both in record order
        names = record_names(datasets, "slider_stickslip")
        for j, record in enumerate(f["record"].to_numpy()[first]):
            name = f"force_max_N_pred_{names[record]}"
            pm.Deterministic(name, predicted[j])
            builder.reported.append(name)
    if (~stick).any():
        # The strength's relative scatter (σ, or the stick-slip rows' stated one) on the
        # peak strength S* = F_min + kV t_peak + max g: the column's scale without the
        # F_min term (here F_min is each row's start, not a fitted level).
        rel = sigma if sigma is not None else float(np.median(
            f["force_max_sd_N"].to_numpy()[stick] / f["force_max_N"].to_numpy()[stick]))
        if rho is not None:
            # σ is then the AR(1) innovation; a steady row has no observed ε to condition
            # on (no F_max), so its strength scatters with the stationary σ/√(1 − ρ²)
            rel = rel / pt.sqrt(1.0 - rho**2)
        t_peak, gap = slider_peak_gap(velocity_um_s=v[~stick], force_min_N=fmin[~stick],
                                      stiffness_N_m=k[~stick], normal_load_N=fn[~stick],
                                      mu_s0=mu0_at(~stick), beta_s=beta)
        scale = rel * (fmin[~stick] + k[~stick] * v[~stick] * 1e-6 * t_peak + gap)
        pm.Potential("steady_rows_slider", pm.logcdf(pm.Normal.dist(0.0, 1.0),
                                                     -gap / scale).sum())
        observed["steady_rows_slider"] = f[~stick]


def slider_loading_start(f):
    """``F_min`` of each slider row: the force its loading started from [N].

    Each row's observed ``force_min_N``: a record's cycles start from different
    forces, read off the trace far more precisely than ``F_max`` scatters, and that
    spread informs βs (the module docstring says why the slider keeps it while the
    column fits a level).
    """
    return f["force_min_N"].to_numpy()


def slider_stick_times(f):
    """Each slider row's observed stick time ``(F_max − F_min)/(kV)`` [s], ``F_min`` its
    loading start (:func:`slider_loading_start`): where the likelihood reads the
    strength (:func:`slider_stickslip`)."""
    rate = f["stiffness_N_m"].to_numpy(float) * f["velocity_um_s"].to_numpy(float) * 1e-6
    return (f["force_max_N"].to_numpy(float) - slider_loading_start(f)) / rate


def previous_cycle(f):
    """Index of each row's previous cycle in the same record (−1 for none).

    Rows of a record reduced from a trace carry ``cycle`` (their order in time,
    consecutive); other rows have no previous cycle.
    """
    prev = np.full(len(f), -1)
    if "cycle" not in f:
        return prev
    record = f["record"].to_numpy() if "record" in f else np.zeros(len(f))
    cycle = f["cycle"].to_numpy()
    same = (record[1:] == record[:-1]) & (cycle[1:] == cycle[:-1] + 1)
    prev[1:][same] = np.flatnonzero(same)
    return prev


def record_names(datasets, kind) -> list:
    """One variable-safe name per file of ``kind`` (its stem), in order, made unique."""
    names = []
    for ds in datasets:
        if ds.kind == kind:
            stem = re.sub(r"\W", "_", Path(str(ds.path)).stem)
            names.append(stem if stem not in names else f"{stem}_{len(names)}")
    return names
