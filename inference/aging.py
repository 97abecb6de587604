"""What a stick-slip posterior says about aging and the transition (issue 13).

α = 2 log10(e) H K βs / R is the exponent of the strength S ∝ t^α of a tall
column; at the height of the data the strength grows locally as t^(α·D(x)),
which is what log F_max against log t_stick shows (notebook 03). The
transition velocity V_c is where the quasi-static model stops sticking (its
peak gap max g crosses 0), an extrapolation of that model (DESIGN.md §1: the
paper attributes the transition to an inertial mechanism). Each is computed
per posterior draw with the forward functions of :mod:`janssen.models`.
"""

import math

import numpy as np
from janssen.models.friction import (
    aging_exponent_of_product,
    aging_rate_at,
    force_min_level,
    humidity_law_at,
    humidity_offset,
    mu_static_aged,
)
from janssen.models.janssen import janssen_argument
from janssen.models.scenes import DEFAULT_HEIGHT_M
from janssen.models.special import dlog_exprel
from janssen.models.stick import solve_peak_gap

from .summary import draw_summary

__all__ = ["VC_LABEL", "VC_SEARCH_DECADES", "VC_ITERATIONS", "VC_RTOL",
           "local_aging_exponent",
           "transition_velocity", "derived_quantities"]

#: V_c is searched over the data's velocities widened by this many decades each side.
VC_SEARCH_DECADES = 2.0
#: Most evaluations of the peak gap in the search for V_c after its two ends (Newton's
#: steps, or bisections in log10 V where a step leaves the bracket: 60 of them reach 2^-60
#: of the interval, below rounding; Newton needs 5–10).
VC_ITERATIONS = 60
#: Newton step in log10 V at which a draw's V_c is taken as found (quadratic convergence:
#: the error is then far below it).
VC_RTOL = 1e-13

_LN10 = math.log(10.0)
#: How V_c is labelled wherever it is reported (DESIGN.md §1: the paper attributes the
#: transition to an inertial mechanism, not to the quasi-static tangency).
VC_LABEL = "quasi-static extrapolation"


def local_aging_exponent(*, height_m, p_s, q_s, constants):
    """Local exponent of the strength, ``d ln S / d ln t = α·D(x)`` [-].

    ``S(t) = F₊₁(H; K µs(t))`` (eq. 1 with ``K µs(t) = p_s + q_s log10(t/t_at)``)
    grows as ``t^α`` with ``α = 2 log10(e) H K βs / R`` only for a tall column,
    where ``exprel(x) ≈ eˣ/x``; at ``x = 2 K µs H / R`` of order 1 (H = 4.3 R) the
    local slope is ``α·D(x)``, ``D = d ln exprel/dx`` (:func:`~janssen.models.dlog_exprel`).

    Parameters
    ----------
    height_m : float
        Column height ``H`` [m].
    p_s : array_like
        ``K·µs`` at the stick time where the slope is taken [-].
    q_s : array_like
        ``K·βs`` [-].
    constants : Constants
        Supplies ``R``.
    """
    x = janssen_argument(height_m, p=p_s, constants=constants)
    return aging_exponent_of_product(height_m, q_s, constants.radius_m) * dlog_exprel(x)


def transition_velocity(*, p_s0, q_s, height_m, force_min_N, lo_um_s, hi_um_s, constants,
                        force_min_slope_N=0.0, iterations=VC_ITERATIONS, rtol=VC_RTOL):
    """Transition velocity ``V_c`` [µm/s] of the quasi-static stick-slip model, per draw.

    ``V_c`` is where the peak gap ``G(V) = max_t g(t; V)`` (``g = S(t) − F_min − kVt``,
    eqs. 2–3, :func:`~janssen.models.solve_peak_gap`) crosses 0: the column at the
    median strength (``ε = 0``) sticks and slips below it and slides steadily above it.
    Under the likelihood's strength scatter ``S(t) e^ε`` a cycle sticks with probability
    ``1 − Φ(ε_min/σ)`` (:func:`~janssen.models.stick.margin_rows`), which is ½ exactly
    here (``ε_min = 0``): ``V_c`` is the median transition, not a sharp one.
    An extrapolation of the model: the paper attributes the transition to an
    inertial mechanism (:data:`VC_LABEL`).

    ``G`` falls with ``V`` (the load ``kVt`` grows with ``V`` at every ``t``) as long
    as ``F_min`` does not fall with ``V``, so the root is unique. It is found for all
    draws at once by Newton's method on ``u = log10 V``,
    safeguarded by bisection. The derivative is the envelope theorem's, ``dG/dV =
    ∂g/∂V`` at the fixed ``t_peak``, so ``dG/du = −ln 10 · (k V t_peak + dF_min/d ln V)``
    costs nothing beyond ``G``. With a constant ``F_min``, ``G`` is the maximum over
    ``t`` of functions affine in ``V`` (convex, falling), and in ``u`` close to linear
    (the strength at the peak grows as a small power ``α`` of ``t_peak ∝ 1/V``), so
    Newton from the sticking end ``lo_um_s`` reaches the root in 5–7 evaluations of
    ``G`` where bisection took 60. A step that leaves the bracket (a law ``F_min(V)``
    falling fast with ``V``, an overflow) is replaced by the bracket's midpoint: the
    root is found whatever the shape of ``G``.

    Parameters
    ----------
    p_s0, q_s : array_like
        ``K·µs0`` (at the RH of interest) and ``K·βs`` per draw [-].
    height_m : float
        Column height [m].
    force_min_N : float, array_like or callable
        ``F_min`` [N]; a callable of the velocity [µm/s] for a fitted law ``F_min(V)``.
    lo_um_s, hi_um_s : float
        Search interval [µm/s].
    constants : Constants
    force_min_slope_N : float or array_like
        ``dF_min / d log10 V`` [N per decade] of the law ``force_min_N`` (the fitted
        ``f_min_slope``; 0 for a constant ``F_min``). Only Newton's step uses it: a
        wrong value costs iterations, not accuracy.
    iterations : int
        Most evaluations of ``G`` after the two ends (each a bisection at worst, so
        60 reach the rounding of ``log10 V`` on any bracket).
    rtol : float
        A draw is done when its Newton step in ``log10 V`` is below ``rtol`` (``V``
        then known to about ``2.3 rtol`` relative, and far better: the convergence
        is quadratic), or its bracket narrower.

    Returns
    -------
    ndarray
        ``V_c`` per draw; NaN where the interval does not bracket the transition
        (the model sticks at both ends, or slides at both).
    """
    p_s0, q_s = np.broadcast_arrays(np.asarray(p_s0, float), np.asarray(q_s, float))
    f_min = force_min_N if callable(force_min_N) else (lambda v: force_min_N)

    def peak_gap(log10_v):
        """``(t_peak [s], G [N])`` of every draw at ``V = 10**log10_v`` [µm/s]."""
        v = 10.0**log10_v
        with np.errstate(over="ignore", invalid="ignore"):
            return solve_peak_gap(velocity_um_s=v, force_min_N=f_min(v), height_m=height_m,
                                  p_s0=p_s0, q_s=q_s, constants=constants)

    # the bracket [lo, hi] in log10 V holds the root: G > 0 at lo, not at hi
    lo = np.full(p_s0.shape, math.log10(lo_um_s))
    hi = np.full(p_s0.shape, math.log10(hi_um_s))
    t_peak, gap = peak_gap(lo)
    bracketed = (gap > 0) & ~(peak_gap(hi)[1] > 0)
    x, done = lo.copy(), ~bracketed
    load_per_velocity = constants.stiffness_N_m * 1e-6  # k [N/m] times 1 µm/s, per s
    for _ in range(iterations):
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            # dG/d log10 V = ln 10 · V · ∂g/∂V (envelope theorem), ∂g/∂V = −k t_peak − dF_min/dV
            step = gap / (_LN10 * load_per_velocity * t_peak * 10.0**x + force_min_slope_N)
        newton = x + step
        inside = np.isfinite(newton) & (newton > lo) & (newton < hi)
        # where x is a root to rounding (G = 0 exactly: hi is there, or the bracket has
        # shrunk to rounding) it stays; else Newton's step, or the bracket's midpoint
        done |= (gap == 0) | (hi - lo <= rtol)
        x = np.where(done, x, np.where(inside, newton, 0.5 * (lo + hi)))
        done |= inside & (np.abs(step) <= rtol)
        if done.all():
            break
        t_peak, gap = peak_gap(x)
        sticks = gap > 0
        lo, hi = np.where(sticks, x, lo), np.where(sticks, hi, x)
    return np.where(bracketed, 10.0**x, np.nan)


def _stickslip_setting(frame, values, constants):
    """Height [m], the F_min law (a callable of V [µm/s]), its slope ``dF_min/d log10 V``
    [N per decade] and its description."""
    height = float(frame["height_mm"].mean() * 1e-3) if "height_mm" in frame \
        else DEFAULT_HEIGHT_M
    if "f_min" in values:
        # The fitted F_min level [N] and its slope [N per decade of V/V_ref].
        level, slope = values["f_min"], values.get("f_min_slope", 0.0)

        def force_min(v):
            return force_min_level(v, f_min=level, f_min_slope=slope, constants=constants)

        return height, force_min, slope, "F_min: the fitted level f_min"
    median = float(frame["force_min_N"].median())
    return height, (lambda v: median), 0.0, f"F_min: the rows' median, {median:.4g} N"


def derived_quantities(values, rows, frame, constants, ci_prob) -> dict:
    """α (tall-column limit) with the local exponent beside it, and ``V_c``.

    Parameters
    ----------
    values : dict
        ``{name: draws or fixed value}`` (:func:`.conditions.quantities_at`).
    rows : dict
        :func:`.conditions.row_values`.
    frame : DataFrame or None
        The stick-slip rows (stick and steady) of the fit.
    constants : Constants
    ci_prob : float

    Returns
    -------
    dict
        ``alpha`` and ``alpha_local`` where the model holds βs; ``v_c_um_s`` where
        the rows hold both stick-slip and steady rows. Each a :func:`draw_summary`
        with ``conditions`` and a ``note``.
    """
    out = {}
    if frame is None or "q_s" not in values or "p_s0" not in values:
        return out
    height, force_min, f_min_slope, f_min_text = _stickslip_setting(frame, values,
                                                                      constants)
    data = rows.get("stickslip", {})
    rh = float(np.median(data["rh_pct"])) if data.get("rh_pct", np.empty(0)).size else None
    d_rh = humidity_offset(rh, constants=constants)
    at_rh = {} if rh is None else {"rh_pct": rh}  # RH = 0 % (dry) is a condition too
    # K·µs0 and K·βs at the rows' RH: the scene's own humidity laws (models/scene_stickslip.py),
    # the aging rate's clipped at 0 as the likelihood clips it.
    p_s0 = humidity_law_at(d_rh, value=values["p_s0"], c_rh=values.get("q_rh_s", 0.0))
    q_s = aging_rate_at(d_rh, value=values["q_s"], c_rh=values.get("q_rh_beta_s", 0.0))
    alpha = aging_exponent_of_product(height, q_s, constants.radius_m)
    out["alpha"] = {**draw_summary(alpha, ci_prob),
                    "conditions": {"height_m": height},
                    "note": f"2 log10(e) H K βs / R, the tall-column limit at H = "
                            f"{1e3 * height:.4g} mm"}
    times = data.get("stick_time_s", np.empty(0))
    if times.size:
        t = float(np.median(times))
        local = local_aging_exponent(height_m=height,
                                     p_s=mu_static_aged(t, mu_s0=p_s0, beta_s=q_s),
                                     q_s=q_s, constants=constants)
        where = {"height_m": height, "stick_time_s": t, **at_rh}
        out["alpha_local"] = {**draw_summary(local, ci_prob), "conditions": where,
                              "note": f"d ln S / d ln t at H = {1e3 * height:.4g} mm, "
                                      f"t = {t:.3g} s (the rows' median stick time)"}
    steady = frame["regime"].eq("steady") if "regime" in frame else frame["force_max_N"].isna()
    if steady.any() and (~steady).any():
        v = frame["velocity_um_s"].to_numpy(float)
        widen = 10.0**VC_SEARCH_DECADES
        v_c = transition_velocity(p_s0=p_s0, q_s=q_s, height_m=height, force_min_N=force_min,
                                  force_min_slope_N=f_min_slope, lo_um_s=v.min() / widen,
                                  hi_um_s=v.max() * widen, constants=constants)
        found = np.isfinite(v_c)
        summary = draw_summary(v_c[found], ci_prob) if found.sum() > 1 else {
            k: None for k in ("mean", "sd", "ci_low", "ci_high")}
        out["v_c_um_s"] = {**summary, "label": VC_LABEL,
                           "bracketed": float(found.mean()),
                           "conditions": {"height_m": height, **at_rh},
                           "note": f"{VC_LABEL} of the model's tangency (max g = 0: "
                                   "a cycle sticks there with probability 1/2); "
                                   f"{f_min_text}; bracketed in {found.mean():.0%} of "
                                   "the draws"}
    return out
