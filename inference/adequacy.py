"""Model adequacy: does the fitted model describe the data?

The sampler diagnostics (:func:`.summary.diagnostics`) say whether the
posterior was computed well; they say nothing of whether the model is the
right one. A paper slider fitted as a granular column samples perfectly and
is nonsense. :func:`assess` answers the second question with checks that
need nothing but the data, the posterior and the forward models, so they
carry over to data nobody on the team made.

Every likelihood of :mod:`janssen.models.scenes` is Normal on a scale of its
own (``log F``, ``µ``, the tilt in degrees), so each observed variable (a
*block*) gives, per posterior draw ``s`` and observation ``i``, a location
``m_si`` and a scale ``σ_s`` (or the file's per-row sd). They are computed
in NumPy from :mod:`janssen.models` (no compiled PyTensor function) on at
most :data:`MAX_DRAWS` evenly thinned draws. The checks, each a small pure
function with its null distribution:

``loo_pit``
    Leave-one-out probability integral transform ``u_i = P(y_i* ≤ y_i |
    y_−i)``, by truncated importance sampling (Ionides 2008: weights
    ``1/p(y_i | θ_s)`` capped at ``√S`` times their mean). Under the model the
    ``u_i`` are close to iid U(0, 1); the p-value is the two-sided
    Kolmogorov–Smirnov test against U(0, 1) (needs :data:`MIN_PIT_POINTS`).
``outliers``
    The most extreme ``u_i``: ``p = 1 − (1 − 2·min_i min(u_i, 1 − u_i))^n``
    (Šidák), for a few observations far outside the predictive.
``residual_structure``
    Lag-1 autocorrelation ``r₁`` of the standardized posterior-mean
    residuals ordered by the block's covariate (height, or velocity where it
    varies; for a record's events, time order) within groups of the other
    conditions. A wrong functional form (a force offset, a missing term)
    leaves runs of same-sign residuals. Under iid residuals
    ``z = r₁·√(pairs)`` is N(0, 1); one-sided (positive ``r₁``). Residuals
    of a fit are slightly negatively correlated, so the test is conservative.
``noise``
    The fitted noise against the noise the data show by themselves: the
    scatter of the residuals within replicate groups (rows of identical
    conditions; for stick-slip events the same V, H, RH: the event-to-event
    scatter), pooled, ``s_w`` with ``ν = n − m`` degrees of freedom. Two
    tests, Bonferroni-combined: lack of fit, ``T = Σ_g n_g r̄_g² / s_w²``
    against ``m·F(m, ν)`` (group-mean residuals as large as replicate scatter
    allows; conservative with fitted parameters), and the fitted σ,
    ``ν s_w² / σ̂² ~ χ²_ν`` (a σ inflated to cover a misfit is far above the
    scatter). Where the file gives per-row sds instead of a fitted σ:
    ``Σ (e_i / sd_i)² ~ χ²_n`` (upper tail). Needs ``ν ≥`` :data:`MIN_NOISE_DOF`.

``stick_times``
    Slider stick-slip rows that carry their own ``t_stick_s`` (an events
    table, a simulated one): the stick times the likelihood reads the strength
    at, ``(F_max − F_min)/(kV)``, against that column. Both measure how long
    each cycle loaded, so they agree where ``F_min`` is the force the cycle's
    loading started from; where it is the force after the row's own slip (an
    events table's ``force_min_N`` read without its ``force_start_N``) they do
    not. Not a p-value: the statistic is their Pearson correlation ``r`` and
    the check fails below :data:`STICK_TIME_MIN_R` (0.8); reported only for
    rows with a ``t_stick_s`` column (a record reduced by the fit has none). On the real k = 168
    record's events table, read as its record is, r = 0.93 (the cycles'
    loading slopes scatter by ~10 %: t_stick_s is a time, the other a force
    over kV); read from the wrong F_min, 0.45; a table simulated with βs =
    0.03 and independent post-slip forces, 1.00 against 0.06. It is outside
    the Bonferroni family (a threshold on ``r``, not on a p-value) but a
    failure makes the fit a misfit all the same.

A check that cannot be computed for these data (too few rows, no
replicates) is reported with ``"ok": null`` and a note, and does not count.
The model fits when every applicable check has ``p ≥ ALPHA / k`` (Bonferroni
over the ``k`` applicable checks; within a check, blocks are combined the
same way), so the family-wise false-alarm rate is at most :data:`ALPHA` as
far as the nulls hold.

Measured false-alarm rate (``python -m janssen.inference.validation.adequacy_study``,
:func:`~janssen.inference.validation.adequacy_study.simulation_study`: data
simulated with ``janssen simulate`` from the
bundled designs at the paper's values and the bundled noise, fitted with NUTS,
2 chains × 300 draws, 300 tune, 30 datasets a scene, seed 0): flagged in
column 2/30, stickslip 1/30, slider 1/30, tripod 0/30, static Janssen 0/30,
column against velocity and RH 0/30; 4/180 = 2.2 % overall
(:data:`RATES_MEASURED`). On data from another model
the flag fires: the paper-slider record fitted as a column (residuals ~40×
the event-to-event scatter), a column with a constant force offset.

Cost (mean of the study, a loaded two-core machine): 15–50 ms a fit, 100 ms
for stick-slip (one vectorised stick-time solve over draws × rows).
"""

import math

import numpy as np
from janssen.models import log_janssen_force, mu_dynamic
from janssen.models.friction import aging_rate_at, humidity_law_at, humidity_offset
from janssen.models.janssen import log_wall_stress
from janssen.models.model_builder import varies
from janssen.models.pooling import PARAMETER_KINDS
from janssen.models.scenes import previous_cycle, slider_stick_times
from janssen.models.stick import log_strength, slider_log_strength

from .kolmogorov import ks_uniform

__all__ = ["ALPHA", "MAX_DRAWS", "MIN_PIT_POINTS", "MIN_PAIRS", "MIN_NOISE_DOF",
           "STICK_TIME_MIN_R", "RATES_MEASURED", "assess", "stick_time_agreement",
           "block_predictions", "loo_pit", "pit_uniformity", "pit_outliers",
           "residual_structure", "replicate_noise", "verdict"]

#: Family-wise false-alarm rate the thresholds aim at (Bonferroni over checks).
ALPHA = 0.05
#: Posterior draws used (evenly thinned): enough for PIT to ~0.003, cheap.
MAX_DRAWS = 400
#: Fewest observations for a uniformity test of the LOO-PIT.
MIN_PIT_POINTS = 5
#: Fewest adjacent residual pairs for the lag-1 autocorrelation.
MIN_PAIRS = 5
#: Fewest within-replicate degrees of freedom for the noise check.
MIN_NOISE_DOF = 2
#: Truncation of the importance weights, in units of their mean × √S (Ionides 2008).
WEIGHT_CAP = 1.0
#: Least correlation of a slider's likelihood stick times with its rows' own
#: ``t_stick_s`` (the ``stick_times`` check; module docstring).
STICK_TIME_MIN_R = 0.8
#: Smallest scale [likelihood units] treated as a scale (guards 0/0 on exact data).
TINY_SCALE = 1e-12

#: False-alarm rates measured by :func:`simulation_study` (scene: (flagged, sims)).
RATES_MEASURED = {"column": (2, 30), "stickslip": (1, 30), "slider": (1, 30),
                  "tripod": (0, 30), "static_janssen": (0, 30), "column_velocity": (0, 30)}

# Block name -> (x column, x label, group columns, replicate columns, what may not apply).
_LAYOUT = {
    "obs_column": ("height_mm", "height H [mm]", ("direction", "velocity_um_s", "rh_pct"),
                   ("height_mm", "direction", "velocity_um_s", "rh_pct"),
                   "the column model"),
    "obs_slider": ("velocity_um_s", "velocity V [µm/s]", ("rh_pct",),
                   ("velocity_um_s", "rh_pct"), "the slider's friction law"),
    "obs_stickslip": ("velocity_um_s", "velocity V [µm/s]", ("height_m", "rh_pct"),
                      ("velocity_um_s", "height_m", "rh_pct"),
                      "the column model (Janssen strength with aging)"),
    "obs_slider_stickslip": ("velocity_um_s", "velocity V [µm/s]",
                             ("stiffness_N_m", "normal_load_N", "rh_pct"),
                             ("velocity_um_s", "stiffness_N_m", "normal_load_N", "rh_pct"),
                             "the slider stick-slip model (F_N µs(t), log-time aging)"),
    "obs_tripod": (None, "trial (row order)", (), (), "a single µs"),
    "obs_static_janssen": ("height_mm", "height H [mm]", ("direction",),
                           ("height_mm", "direction"), "the static Janssen model"),
    "obs_wall_stress": ("sensor_height_mm", "sensor height z [mm]",
                        ("direction", "velocity_um_s", "height_mm", "rh_pct"),
                        ("sensor_height_mm", "height_mm", "direction", "velocity_um_s",
                         "rh_pct"), "the wall-stress profile K·σ_zz(H − z)"),
}
_SCALE_UNIT = {"obs_column": "log F", "obs_slider": "µ", "obs_stickslip": "log F_max",
               "obs_slider_stickslip": "log F_max",
               "obs_tripod": "deg", "obs_static_janssen": "log F",
               "obs_wall_stress": "log σ_rr"}


# --------------------------------------------------------------------------
# posterior predictive locations and scales, in NumPy
# --------------------------------------------------------------------------


def _thinned(posterior, max_draws):
    """Posterior variables as flat (S,) arrays of at most ``max_draws`` draws."""
    first = next(iter(posterior.data_vars))
    total = int(np.prod(posterior[first].shape[:2]))
    keep = np.unique(np.linspace(0, total - 1, min(total, max_draws)).round().astype(int))

    def get(name):
        a = np.asarray(posterior[name])
        return a.reshape(total, *a.shape[2:])[keep]

    return get, len(keep)


def _values(posterior, fixed, max_draws):
    """``value(name, default)``: draws (S,) of a parameter, its fixed value, or default."""
    get, S = _thinned(posterior, max_draws)
    names = set(posterior.data_vars)

    def value(name, default=None):
        if name in names:
            return get(name).astype(float)
        if name in fixed:
            return np.full(S, float(fixed[name]))
        if default is None:
            raise KeyError(name)
        return np.full(S, float(default))

    return value, S


def _col(draws):
    """Draws ``(S,)`` of a shared parameter as ``(S, 1)``; a pooled one's ``(S, n)`` (its
    run's value at each row, :func:`_at_rows`) as they are."""
    return draws[:, None] if np.ndim(draws) == 1 else draws


#: The rows' kind of each observed variable (a pooled parameter's run index).
_KIND = {"obs_column": "column", "obs_slider": "slider", "obs_stickslip": "stickslip",
         "obs_static_janssen": "static_janssen", "obs_tripod": "tripod",
         "obs_wall_stress": "wall_stress", "obs_slider_stickslip": "slider_stickslip"}


def _at_rows(value, pool, name, frame):
    """``value`` with each pooled parameter's draws ``(S, runs)`` taken at the run of
    each row of ``frame`` (a block's rows: its index is the row's place among the rows
    of its kind), ``(S, n)``; shared parameters as ``value`` gives them."""
    kind = _KIND.get(name)
    if pool is None or kind not in pool.rows:
        return value
    rows = frame.index.to_numpy()

    def at(param, default=None):
        draws = value(param, default)
        if param in pool.names and np.ndim(draws) == 2 and kind in _pooled_kinds(pool, param):
            return draws[:, pool.index(param, kind)[rows]]
        return draws

    return at


def _pooled_kinds(pool, name):
    return [k for k in PARAMETER_KINDS[name] if k in pool.rows]


def _column_mu(f, value, constants):
    """µd(V, RH) of the column's own law at the rows of ``f``, per draw (S, n)."""
    # a file without velocities has one (no b is held): its term is 0, like RH's
    decades = (np.log10(f["velocity_um_s"].to_numpy() / constants.v_ref_um_s)
               if "velocity_um_s" in f else 0.0)
    d_rh = f["rh_pct"].to_numpy() - constants.rh_ref_pct if "rh_pct" in f else 0.0
    return _col(value("mu_d_ref")) + _col(value("b", 0.0)) * decades \
        + _col(value("c_rh", 0.0)) * d_rh


def _wall_stress_block(f, value, constants):
    """``log σ_rr`` of the wall-stress rows (:mod:`janssen.models.scene_wall_stress`)."""
    K = _col(value("K"))
    loc = log_wall_stress(f["height_mm"].to_numpy() * 1e-3,
                          f["sensor_height_mm"].to_numpy() * 1e-3, K=K,
                          p=K * _column_mu(f, value, constants),
                          direction=f["direction"].to_numpy(), constants=constants)
    y = np.log(f["wall_stress_Pa"].to_numpy())
    if "wall_stress_sd_Pa" in f:
        return y, loc, (f["wall_stress_sd_Pa"] / f["wall_stress_Pa"]).to_numpy()[None, :], False
    return y, loc, _col(value("sigma_wall_stress")), True


def _janssen_block(f, value, constants, *, mu_name, sigma_name, slopes=False):
    K = value("K", 1.0)
    mu = _column_mu(f, value, constants) if slopes else _col(value(mu_name))
    loc = log_janssen_force(f["height_mm"].to_numpy() * 1e-3, p=_col(K) * mu,
                            direction=f["direction"].to_numpy(), constants=constants)
    y = np.log(f["force_N"].to_numpy())
    if "force_sd_N" in f:
        return y, loc, (f["force_sd_N"] / f["force_N"]).to_numpy()[None, :], False
    return y, loc, _col(value(sigma_name)), True


def _slider_block(f, value, constants):
    rh = f["rh_pct"].to_numpy() if "rh_pct" in f else None
    loc = mu_dynamic(f["velocity_um_s"].to_numpy()[None, :],
                     None if rh is None else rh[None, :],
                     mu_ref=_col(value("mu_ref_slider")),
                     b=_col(value("b_slider", 0.0)), c_rh=_col(value("c_rh_slider", 0.0)),
                     constants=constants)
    loc = np.broadcast_to(loc, (len(value("mu_ref_slider")), len(f)))
    # relative noise (models.scenes._slider_scene): sd σ·µ
    return f["mu"].to_numpy(), loc, _col(value("sigma_slider")) * np.abs(loc), True


def _stickslip_block(f, value, constants):
    K = _col(value("K", 1.0))
    # the scene's humidity laws (models.scene_stickslip), βs(RH) clipped at 0 as there
    d_rh = humidity_offset(f["rh_pct"].to_numpy() if "rh_pct" in f else None,
                           constants=constants)
    p_s0 = humidity_law_at(d_rh, value=K * _col(value("mu_s0")),
                           c_rh=K * _col(value("c_rh_s", 0.0)))
    q_s = aging_rate_at(d_rh, value=K * _col(value("beta_s", 0.0)),
                        c_rh=K * _col(value("c_rh_beta_s", 0.0)))
    v = f["velocity_um_s"].to_numpy()
    # the fitted F_min level (models.scene_stickslip), not the rows' observed F_min
    fmin = _col(value("f_min")) + _col(value("f_min_slope", 0.0)) * np.log10(
        v / constants.v_ref_um_s)
    # The likelihood's centre (models.scene_stickslip.column_stickslip): the log strength
    # at the stick time the observed F_max gives from the draw's level, t = (F_max −
    # F_min(V))/(kV). y ↦ ε = y − loc is monotone on the slip branch, so the Normal CDF
    # here is the model's CDF of log F_max up to the truncation at the threshold of
    # sticking; a draw that puts the level at or above a row's F_max cannot predict it
    # (NaN: zero weight). The weights 1/p(y | θ) leave out the Jacobian, as the slider's.
    fmax = f["force_max_N"].to_numpy()
    rise = fmax - fmin
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(rise > 0, rise, np.nan) / (constants.stiffness_N_m * v * 1e-6)
        loc = log_strength(t, height_m=f["height_m"].to_numpy(), p_s0=p_s0,
                           q_s=q_s, constants=constants)
    y = np.log(f["force_max_N"].to_numpy())
    if "force_max_sd_N" in f:
        return y, loc, (f["force_max_sd_N"] / f["force_max_N"]).to_numpy()[None, :], False
    return y, loc, _col(value("sigma_stickslip")), True


def _slider_stickslip_block(f, value):
    mu0 = _col(value("mu_s0_slider"))
    beta = np.maximum(_col(value("beta_s_slider", 0.0)), 0.0)
    # The likelihood's centre (models.scene_stickslip.slider_stickslip): the log strength
    # at the observed stick time. y ↦ ε = y − loc is monotone on the slip branch, so the
    # Normal CDF here is the model's CDF of log F_max and the PIT is exact; the weights
    # 1/p(y | θ) leave out the change of variables' Jacobian, which moves little across
    # draws.
    loc = slider_log_strength(slider_stick_times(f), normal_load_N=f["normal_load_N"].to_numpy(),
                              mu_s0=mu0, beta_s=beta)
    y = np.log(f["force_max_N"].to_numpy())
    if "force_max_sd_N" in f:
        return y, loc, (f["force_max_sd_N"] / f["force_max_N"]).to_numpy()[None, :], False
    sigma = _col(value("sigma_slider_stickslip")) * np.ones(len(f))
    rho = _col(value("rho_slider_stickslip", 0.0))
    # AR(1) scatter (models.scenes._slider_stickslip): the one-step-ahead conditional.
    prev = previous_cycle(f.reset_index(drop=True))
    has = prev >= 0
    j = np.maximum(prev, 0)
    loc = loc + np.where(has, rho * (y[j] - loc[:, j]), 0.0)
    sigma = sigma * np.where(has, 1.0, 1.0 / np.sqrt(1.0 - rho**2))
    return y, loc, sigma, True


def _tripod_block(f, value):
    mu = value("mu_s_static")
    loc = _col(np.degrees(np.arctan(mu))) * np.ones(len(f))
    return f["tilt_deg"].to_numpy(), loc, _col(value("sigma_tilt")), True


def block_predictions(spec, posterior, *, max_draws=MAX_DRAWS) -> dict:
    """Location and scale of each observed variable's likelihood, per draw.

    Parameters
    ----------
    spec : ModelSpec
        The built model (its ``observed`` frames, ``fixed`` values, constants).
    posterior : xarray.Dataset
        Posterior draws (chain, draw).
    max_draws : int
        Draws used, evenly thinned.

    Returns
    -------
    dict
        ``{block: {"y": (n,), "loc": (S, n), "scale": (S, n) or (1, n),
        "sigma_free": bool, "frame": DataFrame}}`` on the likelihood's scale
        (``log F``, ``µ``, degrees). Blocks the module cannot predict (a
        column under a gap law) are left out with ``{"error": reason}``.
    """
    shared_value, _ = _values(posterior, spec.fixed, max_draws)
    c = spec.constants
    out = {}
    for name, f in spec.observed.items():
        if name not in _LAYOUT:
            continue
        value = _at_rows(shared_value, getattr(spec, "pool", None), name, f)
        try:
            if name in ("obs_column", "obs_wall_stress"):
                if {"kappa", "b_col"} & set(posterior.data_vars) or (
                        "b" not in spec.parameters and "b" not in spec.fixed
                        and varies(f, "velocity_um_s")):
                    raise KeyError("gap laws")  # the slider's b enters: not predicted here
                y, loc, scale, free = _wall_stress_block(f, value, c) \
                    if name == "obs_wall_stress" else _janssen_block(
                        f, value, c, mu_name="mu_d_ref", sigma_name="sigma_column", slopes=True)
            elif name == "obs_static_janssen":
                y, loc, scale, free = _janssen_block(f, value, c, mu_name="mu_s_static",
                                                     sigma_name="sigma_static")
            elif name == "obs_slider":
                y, loc, scale, free = _slider_block(f, value, c)
            elif name == "obs_stickslip":
                y, loc, scale, free = _stickslip_block(f, value, c)
            elif name == "obs_slider_stickslip":
                y, loc, scale, free = _slider_stickslip_block(f, value)
            else:
                y, loc, scale, free = _tripod_block(f, value)
        except KeyError as err:
            out[name] = {"error": f"not predicted ({err.args[0]} not in the posterior)"}
            continue
        scale = np.maximum(np.broadcast_to(scale, loc.shape), TINY_SCALE)
        out[name] = {"y": np.asarray(y, float), "loc": np.asarray(loc, float), "scale": scale,
                     "sigma_free": free, "frame": f}
    return out


# --------------------------------------------------------------------------
# the checks: small pure functions
# --------------------------------------------------------------------------


def loo_pit(y, loc, scale, *, cap=WEIGHT_CAP):
    """Leave-one-out PIT of each observation under a Normal predictive.

    Parameters
    ----------
    y : (n,) array
        Observations on the likelihood's scale.
    loc, scale : (S, n) arrays
        Location and scale of ``p(y_i | θ_s)`` per posterior draw; NaN
        locations (a draw that cannot predict the row) get zero weight.
    cap : float
        Importance weights ``1/p(y_i | θ_s)`` are truncated at
        ``cap · √S · mean`` (truncated importance sampling, Ionides 2008,
        J. Comput. Graph. Stat. 17, 295), which bounds their variance.

    Returns
    -------
    (n,) array
        ``u_i`` in [0, 1]; NaN where no draw predicts the row.
    """
    # scipy (.stats: +1.1 s) when a check runs, not for janssen check (imports us via fitting)
    from scipy.special import ndtr

    z = (y[None, :] - loc) / scale
    ok = np.isfinite(z)
    z = np.where(ok, z, 0.0)
    # log 1/p(y|θ) up to a constant per row: z²/2 + log σ.
    log_w = np.where(ok, 0.5 * z**2 + np.log(scale), -np.inf)
    with np.errstate(invalid="ignore"):  # a row no draw predicts: all -inf
        log_w -= np.max(log_w, axis=0, keepdims=True)
    w = np.where(ok, np.exp(log_w), 0.0)
    n_ok = ok.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = w.sum(axis=0) / n_ok
        w = np.minimum(w, cap * np.sqrt(n_ok) * mean)
        pit = (w * ndtr(z)).sum(axis=0) / w.sum(axis=0)
    return np.where(n_ok > 0, np.clip(pit, 0.0, 1.0), np.nan)


def _check(statistic, threshold, p_value, ok, note, **extra):
    return {"statistic": None if statistic is None else float(statistic),
            "threshold": None if threshold is None else float(threshold),
            "p_value": None if p_value is None else float(p_value),
            "ok": ok, "note": note, **extra}


def _not_applicable(note):
    return _check(None, None, None, None, note)


def pit_uniformity(pit, *, alpha):
    """Kolmogorov–Smirnov test of LOO-PIT values against U(0, 1).

    Null: iid U(0, 1) (the model generated the data). Statistic: the KS
    distance D; fails when its p-value is below ``alpha``.
    """
    u = np.asarray(pit, float)
    u = u[np.isfinite(u)]
    if u.size < MIN_PIT_POINTS:
        return _not_applicable(f"{u.size} observations; the uniformity test needs "
                               f"{MIN_PIT_POINTS}")
    d, p = ks_uniform(u)
    ok = bool(p >= alpha)
    note = (f"LOO-PIT of {u.size} observations uniform (KS D = {d:.2f})" if ok
            else f"LOO-PIT of {u.size} observations not uniform (KS D = {d:.2f}, "
                 f"mean {u.mean():.2f})")
    return _check(d, alpha, p, ok, note)


def pit_outliers(pit, *, alpha):
    """The most extreme LOO-PIT value, Šidák-corrected over the observations.

    Null: iid U(0, 1), so ``P(min_i 2·min(u_i, 1 − u_i) ≤ a) = 1 − (1 − a)^n``.
    Statistic: the number of observations with ``2·min(u, 1 − u) < alpha / n``.
    """
    u = np.asarray(pit, float)
    u = u[np.isfinite(u)]
    if u.size == 0:
        return _not_applicable("no observation predicted")
    tail = 2.0 * np.minimum(u, 1.0 - u)
    smallest = float(tail.min())
    p = -math.expm1(u.size * math.log1p(-min(smallest, 1.0 - 1e-16))) if smallest > 0 else 0.0
    outside = int(np.sum(tail < alpha / u.size))
    ok = bool(p >= alpha)
    note = ("no observation outside the predictive" if ok else
            f"{outside} of {u.size} observations outside the posterior predictive")
    return _check(outside, alpha, p, ok, note)


def residual_structure(z, x, groups, *, alpha):
    """Lag-1 autocorrelation of standardized residuals ordered by a covariate.

    Parameters
    ----------
    z : (n,) array
        Standardized posterior-mean residuals ``(y − E m) / E σ``.
    x : (n,) array
        Covariate to order by (ties keep the row order).
    groups : (n,) array
        Label of the group of other conditions; pairs are taken within groups.
    alpha : float
        Threshold of the two-sided p-value.

    Returns
    -------
    dict
        Statistic ``r₁ = Σ z_i z_{i+1} / Σ z_i²`` (within groups); null: iid
        residuals, ``r₁·√pairs ~ N(0, 1)``; fails on a two-sided p-value below
        ``alpha``: a trend (``r₁ > 0``) or residuals that alternate (``r₁ < 0``).
    """
    # scipy.special when a check runs, not for janssen check (imports us via fitting); not
    # scipy.stats (+0.5–0.7 s, :mod:`.kolmogorov`)
    from scipy.special import ndtr

    z, x, groups = np.asarray(z, float), np.asarray(x, float), np.asarray(groups)
    order = np.lexsort((np.arange(len(z)), x, groups))
    zs, gs = z[order], groups[order]
    same = gs[1:] == gs[:-1]
    pairs = int(same.sum())
    if pairs < MIN_PAIRS or not np.all(np.isfinite(z)):
        return _not_applicable(f"{pairs} ordered residual pairs; the lag-1 test needs "
                               f"{MIN_PAIRS}")
    denom = float(np.sum(zs**2))
    if denom <= 0:
        return _not_applicable("residuals are all zero")
    r1 = float(np.sum(zs[1:][same] * zs[:-1][same]) / denom * len(zs) / (pairs + 1))
    # Both tails: a trend (r > 0) is a wrong functional form; residuals that alternate
    # (r < 0) are rows of two populations interleaved, as push and pull rows of one
    # height fitted as one branch (a column file without its direction column: r =
    # −0.95, which the upper tail alone called "no residual trend").
    p = float(min(1.0, 2.0 * ndtr(-abs(r1) * math.sqrt(pairs))))
    runs = int(np.sum(np.sign(zs[1:][same]) != np.sign(zs[:-1][same]))) + 1
    ok = bool(p >= alpha)
    if ok:
        note = f"no structure in the residuals (lag-1 r = {r1:.2f})"
    elif r1 > 0:
        note = (f"residuals follow a trend (lag-1 r = {r1:.2f}, {runs} sign runs in "
                f"{pairs + 1} points): a wrong functional form")
    else:
        note = (f"residuals alternate (lag-1 r = {r1:.2f}, {runs} sign runs in "
                f"{pairs + 1} points): rows of two populations interleaved (a column "
                "that tells them apart missing?)")
    return _check(r1, alpha, p, ok, note, pairs=pairs)


def replicate_noise(e, replicate, sigma, *, sigma_free, alpha,
                    what="the scatter between replicate rows"):
    """Residuals and fitted noise against the scatter between replicate rows.

    Parameters
    ----------
    e : (n,) array
        Posterior-mean residuals on the likelihood's scale.
    replicate : (n,) array
        Label of each row's replicate group (identical conditions).
    sigma : float or (n,) array
        Posterior-mean noise σ̂ (``sigma_free``), or the file's per-row sd.
    sigma_free : bool
        Whether σ was fitted (else it is the data's own stated noise).
    alpha : float
        Threshold of the combined p-value.
    what : str
        What the replicate scatter is, for the note.

    Returns
    -------
    dict
        With a fitted σ: ``statistic`` = RMS residual / ``s_w`` (pooled
        within-replicate sd of the residuals, ν = n − m); p-value the
        Bonferroni minimum of the lack-of-fit test ``T/m ~ F(m, ν)`` with
        ``T = Σ n_g r̄_g² / s_w²`` and of ``ν s_w²/σ̂² ~ χ²_ν`` (lower tail).
        With stated sds: ``statistic`` = RMS of ``e/sd``, ``Σ (e/sd)² ~ χ²_n``.
    """
    # scipy.special when a check runs, not for janssen check (imports us via fitting); not
    # scipy.stats (+0.5–0.7 s, :mod:`.kolmogorov`)
    from scipy.special import chdtr, chdtrc, fdtrc

    e = np.asarray(e, float)
    if not np.all(np.isfinite(e)):
        return _not_applicable("residuals not finite")
    if not sigma_free:
        sd = np.broadcast_to(np.asarray(sigma, float), e.shape)
        t = float(np.sum((e / sd) ** 2))
        ratio = math.sqrt(t / e.size)
        p = float(chdtrc(e.size, t))  # the χ² upper tail
        ok = bool(p >= alpha)
        note = (f"residuals {ratio:.2g}× the stated noise (force_sd)" if ok or ratio < 10 else
                f"residuals {ratio:.0f}× the stated noise (force_sd)")
        return _check(ratio, alpha, p, ok, note, kind="stated")
    labels, idx = np.unique(np.asarray(replicate), return_inverse=True)
    m, n = len(labels), e.size
    nu = n - m
    if nu < MIN_NOISE_DOF:
        return _not_applicable(f"{nu} within-replicate degrees of freedom (n = {n} rows in "
                               f"{m} conditions); no independent noise estimate")
    counts = np.bincount(idx, minlength=m)
    means = np.bincount(idx, weights=e, minlength=m) / counts
    ss_within = float(np.sum((e - means[idx]) ** 2))
    s_w = math.sqrt(ss_within / nu)
    if s_w <= TINY_SCALE:
        return _not_applicable("replicate rows are identical (no scatter)")
    t = float(np.sum(counts * means**2)) / s_w**2
    p_lof = float(fdtrc(m, nu, t / m))  # the F upper tail
    sig = float(np.mean(sigma))
    p_sigma = float(chdtr(nu, nu * s_w**2 / sig**2))  # the χ² lower tail
    p = min(1.0, 2.0 * min(p_lof, p_sigma))
    ratio = float(np.sqrt(np.mean(e**2)) / s_w)
    ok = bool(p >= alpha)
    note = (f"residuals {ratio:.2g}× and fitted σ {sig / s_w:.2g}× {what} "
            f"(s = {s_w:.3g}, ν = {nu})")
    return _check(ratio, alpha, p, ok, note, kind="replicates", sigma_ratio=sig / s_w,
                  scatter=s_w, dof=nu, p_lack_of_fit=p_lof, p_sigma=p_sigma, what=what)


# --------------------------------------------------------------------------
# putting it together
# --------------------------------------------------------------------------


def stick_time_agreement(frame, *, min_r=STICK_TIME_MIN_R):
    """The ``stick_times`` check (module docstring) of a slider's stick-slip rows.

    Parameters
    ----------
    frame : DataFrame
        The rows of ``obs_slider_stickslip``: ``force_max_N``, ``force_min_N``,
        ``stiffness_N_m``, ``velocity_um_s`` and, for the check to apply,
        ``t_stick_s`` [s].
    min_r : float
        Least Pearson correlation that passes.
    """
    if "t_stick_s" not in frame:
        return _not_applicable("no t_stick_s column to compare the stick times with")
    model = slider_stick_times(frame)
    given = frame["t_stick_s"].to_numpy(float)
    keep = np.isfinite(model) & np.isfinite(given)
    if keep.sum() < MIN_PIT_POINTS or np.ptp(given[keep]) == 0 or np.ptp(model[keep]) == 0:
        return _not_applicable(f"fewer than {MIN_PIT_POINTS} rows with distinct stick times")
    r = float(np.corrcoef(model[keep], given[keep])[0, 1])
    ok = bool(r >= min_r)
    note = ("the stick times (F_max - F_min)/(kV) follow the rows' t_stick_s" if ok else
            "the stick times (F_max - F_min)/(kV) do not follow the rows' t_stick_s: "
            "force_min_N is not where each cycle's loading started (an events table's "
            "force_min_N is the force after the row's own slip: keep its force_start_N)")
    return _check(r, min_r, None, ok, f"{note} (r = {r:.2f})")


def _labels(frame, columns):
    present = [c for c in columns if c in frame]
    if not present:
        return np.zeros(len(frame), int)
    return frame[present].astype(float).round(12).apply(tuple, axis=1).factorize()[0]


def _block_residuals(name, block):
    """Posterior-mean residuals, standardized residuals, LOO-PIT and layout of a block."""
    y, loc, scale = block["y"], block["loc"], block["scale"]
    with np.errstate(invalid="ignore"):
        mean_loc = np.nanmean(np.where(np.isfinite(loc), loc, np.nan), axis=0)
    sigma = np.mean(scale, axis=0)
    e = y - mean_loc
    f = block["frame"]
    x_col, x_label, group_cols, rep_cols, _ = _LAYOUT[name]
    if name == "obs_column" and varies(f, "velocity_um_s"):
        x_col, x_label = "velocity_um_s", "velocity V [µm/s]"
        group_cols = ("direction", "height_mm", "rh_pct")
    x = f[x_col].to_numpy(float) if x_col else np.arange(len(f), dtype=float)
    if x_col and len(x) > 1 and np.all(x == x[0]):
        # One condition (a record's events): row order is time order, where drift shows.
        x_label = f"row order (all at {x_label.split(' [')[0]} = {x[0]:g})"
        x = np.arange(len(f), dtype=float)
    return {"e": e, "z": e / sigma, "sigma": sigma, "pit": loo_pit(y, loc, scale),
            "x": x, "x_label": x_label, "groups": _labels(f, group_cols),
            "replicates": _labels(f, rep_cols), "unit": _SCALE_UNIT[name]}


def _combine(results, alpha):
    """One check from per-block results: Bonferroni over the applicable blocks."""
    applicable = {b: r for b, r in results.items() if r["ok"] is not None}
    if not applicable:
        first = next(iter(results.values()), _not_applicable("no observed variable"))
        return {**first, "blocks": {b: r["note"] for b, r in results.items()}}
    worst_block = min(applicable, key=lambda b: applicable[b]["p_value"])
    worst = applicable[worst_block]
    p = min(1.0, worst["p_value"] * len(applicable))
    note = worst["note"] if len(results) == 1 else f"{worst_block[4:]}: {worst['note']}"
    return {**worst, "p_value": p, "threshold": alpha, "ok": bool(p >= alpha),
            "note": note, "block": worst_block}


def assess(spec, posterior, *, alpha=ALPHA, max_draws=MAX_DRAWS):
    """Model adequacy of a fit: the report of the JSON and the residuals of the figure.

    Parameters
    ----------
    spec : ModelSpec
    posterior : xarray.Dataset
        Posterior draws.
    alpha : float
        Family-wise false-alarm rate (Bonferroni over applicable checks).
    max_draws : int
        Posterior draws used.

    Returns
    -------
    report : dict
        ``{"ok": bool, "checks": {NAME: {"statistic", "threshold", "p_value",
        "ok", "note", ...}}, "verdict": str}``; ``ok`` is True when every
        applicable check passes (``checks[NAME]["ok"]`` is None where it
        does not apply).
    residuals : dict
        Per block: ``x``, ``x_label``, ``z`` (standardized residuals),
        ``pit``, ``unit``, for :func:`.figures.fit_figures`.
    """
    blocks = block_predictions(spec, posterior, max_draws=max_draws)
    residuals = {n: _block_residuals(n, b) for n, b in blocks.items() if "error" not in b}
    skipped = {n: b["error"] for n, b in blocks.items() if "error" in b}
    per = {"loo_pit": {}, "outliers": {}, "residual_structure": {}, "noise": {}}
    pits = np.concatenate([r["pit"] for r in residuals.values()]) if residuals else np.array([])
    for name, r in residuals.items():
        per["residual_structure"][name] = residual_structure(r["z"], r["x"], r["groups"],
                                                             alpha=1.0)
        per["noise"][name] = replicate_noise(r["e"], r["replicates"], r["sigma"],
                                             sigma_free=blocks[name]["sigma_free"], alpha=1.0,
                                             what=_scatter_name(name))
    checks = {"loo_pit": pit_uniformity(pits, alpha=1.0),
              "outliers": pit_outliers(pits, alpha=1.0)}
    checks["residual_structure"] = _combine(per["residual_structure"], 1.0)
    checks["noise"] = _combine(per["noise"], 1.0)
    applicable = [c for c in checks.values() if c["ok"] is not None]
    each = alpha / max(len(applicable), 1)
    for c in applicable:
        c["threshold"] = each
        c["ok"] = bool(c["p_value"] >= each)
        if not c["ok"]:
            c["note"] = _failed_note(c)
    stick_rows = blocks.get("obs_slider_stickslip", {}).get("frame")
    if stick_rows is not None and "t_stick_s" in stick_rows:   # a threshold on r, outside
        checks["stick_times"] = stick_time_agreement(stick_rows)   # the Bonferroni family
    ok = all(c["ok"] is not False for c in checks.values())
    report = {"ok": bool(ok), "checks": checks, "alpha": alpha}
    if skipped:
        report["not_checked"] = skipped
    report["verdict"] = verdict(report, scenes=list(residuals))
    return report, residuals


def _scatter_name(block):
    events = ("obs_stickslip", "obs_slider_stickslip")
    return "the event-to-event scatter" if block in events else \
        "the scatter between replicate rows"


def _failed_note(check):
    return f"{check['note']} (p = {check['p_value']:.1e})"


#: Order in which failed checks are named in the verdict (most telling first).
_VERDICT_ORDER = ("stick_times", "noise", "residual_structure", "loo_pit", "outliers")


def _phrase(name, check):
    """A few words for the verdict line."""
    if name == "noise":
        x = check["statistic"]
        if check.get("kind") == "stated":
            return f"residuals {x:.2g}× the stated noise"
        size = f"{x:.0f}" if x >= 10 else f"{x:.2g}"
        return f"residuals {size}× {check['what']}" + (
            f" (fitted σ {check['sigma_ratio']:.2g}× it)" if check["ok"] is False and x < 3
            else "")
    if name == "residual_structure":
        word = "no residual trend" if check["ok"] is not False else (
            "residual trend" if check["statistic"] > 0 else "residuals alternate")
        return f"{word} (lag-1 r = {check['statistic']:.2f})"
    if name == "stick_times":
        return (f"stick times {'follow' if check['ok'] else 'do not follow'} the rows' "
                f"t_stick_s (r = {check['statistic']:.2f}"
                + ("" if check["ok"] else "; is force_min_N the loading's start?") + ")")
    if name == "loo_pit":
        return ("LOO-PIT not uniform" if check["ok"] is False else "LOO-PIT uniform") + \
            f" (p = {check['p_value']:.2g})"
    return (f"{check['statistic']:.0f} observations outside the predictive"
            if check["ok"] is False else "no outlier")


def verdict(report, *, scenes=()):
    """The one-line verdict: "model fits the data: …" or "model misfit: …; X may not apply"."""
    checks = report["checks"]
    applicable = [(k, checks[k]) for k in _VERDICT_ORDER
                  if k in checks and checks[k]["ok"] is not None]
    if not applicable:
        return "model fit not checked: too few rows for any adequacy check"
    if report["ok"]:
        return "model fits the data: " + ", ".join(_phrase(k, c) for k, c in applicable)
    failed = [(k, c) for k, c in applicable if not c["ok"]]
    blocks = [c.get("block") for _, c in failed if c.get("block")] or list(scenes)
    what = _LAYOUT[blocks[0]][4] if blocks and blocks[0] in _LAYOUT else "the model"
    return ("model misfit: " + ", ".join(_phrase(k, c) for k, c in failed)
            + f"; {what} may not apply")
