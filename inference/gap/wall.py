"""One wall law for column and slider beads: K(V) = p(V)/µ_slider(V), and the static-K check.

The paper's Fig. 3a puts the column's µ = p/K and the slider's µ on the same
axes. If the wall friction of the column's beads *is* the slider's (level
and slope, µ_col(V, RH) ≡ µ_slider(V, RH)), the column's product
p(V) = K(V)·µ_col(V) gives K directly:

    K(V) = p(V) / µ_slider(V)                                   (per draw)

with p(V) the column's fitted product and µ_slider(V) the slider's fitted law,
both from the ``mu_differs`` fit (its column product K·(µd_ref + b_col·d +
c·ΔRH) is a free linear law in log10 V, and its slider law is the slider's;
the two share no parameter but K, which the products do not see). No V_ref
and no anchor enter: K(V) is a ratio of two fitted curves at the data's
velocities. It is evaluated at the column's measured velocities and at one
RH (:func:`evaluation_rh`): the column's RH when the slider's humidity slope
carries µ_slider there, else the slider's RH when the column's own humidity
slope carries p there; when each is at one RH, the two differ and no file
informs a slope, K(V) compares them across the difference, which is reported
(``rh_mismatch_pct``, and a line in the report: at the bundled data's
c_rh = 0.00266 per % RH, 2 % RH is about 4 % in K(V)).

That reading is an assumption (the paper itself gives a reason it may fail:
Hertz contact depths ≈ 30 nm in the column against ≈ 1 µm under the slider's
2 N). It is tested by the static K: a K that moves with V in quasi-static
flow should meet the K measured at rest (tripod + static Janssen) at the
slowest velocities. :func:`one_wall_law` compares K(V_slowest) with the
static K per draw: the check passes when the ``ci_prob`` interval of the
difference covers 0 (the z-score is reported too). A column friction law of
its own whose *level* differs from the slider's fails it; a K that moves and
meets the static K passes it, and so does a column friction law that differs
from the slider's in slope only and meets it at the slowest velocity: force
data cannot tell those two apart (K·µ is one product), which the verdict says.
A failed check refutes the conjunction "one wall law *and* K continuous from
rest to the slowest column velocity" only: a K that moves and meets the
static K below that velocity, or a constant flowing K ≠ static K, fail it
too. :func:`static_tie` evaluates the check with the tie moved below the
slowest velocity (K(V) extrapolated by the fitted laws), for the sensitivity
report.
"""

import numpy as np
import xarray as xr
from janssen.models import mu_dynamic

from ..summary import summarize
from .column import column_friction, parameter_draws

__all__ = ["BUNDLED_C_RH", "one_wall_law", "wall_law_draws", "evaluation_rh", "static_tie"]


#: The humidity slope of the bundled column data's truth [per % RH] (data/make_data.sh),
#: used only to say in words what an RH mismatch between column and slider could mean.
BUNDLED_C_RH = 0.002663


def _summary(draws, name, ci_prob):
    draws = np.asarray(draws, float).reshape(-1)
    tree = xr.DataTree.from_dict({"posterior": xr.Dataset(
        {name: xr.DataArray(draws.reshape(1, -1), dims=("chain", "draw"))})})
    out = summarize(tree, [name], ci_prob=ci_prob)[name]
    return {k: out[k] for k in ("mean", "sd", "ci_low", "ci_high")}


def _rh_of(fit, name):
    """The distinct RH values [%] of an observed variable's rows (empty if none given)."""
    frame = fit.spec.observed[name]
    if "rh_pct" not in frame:
        return np.array([])
    return np.unique(frame["rh_pct"].dropna().to_numpy(float))


def _holds(fit, name) -> bool:
    return name in fit.tree["posterior"] or name in fit.spec.fixed


def evaluation_rh(fit):
    """Where K(V) = p/µ_slider is evaluated: ``(rh_pct, slope, rh_mismatch_pct)``.

    A humidity slope is used wherever a file informs one: with the slider's
    (``c_rh_slider``, which the gap laws give the column too) both curves are
    carried to the column's RH; with the column's own ``c_rh`` only, p is
    carried to the slider's RH. ``slope`` names the slope used (None if
    none). ``rh_mismatch_pct`` is RH_column − RH_slider when each file is at
    one RH and no slope is held (K(V) then compares the two across that
    difference), 0 when the curves are compared at one RH, None when a file
    gives no RH.
    """
    col, sld = _rh_of(fit, "obs_column"), _rh_of(fit, "obs_slider")
    if _holds(fit, "c_rh_slider"):
        rh = float(np.median(col)) if col.size else float(np.median(sld))
        return rh, "c_rh_slider", 0.0
    if sld.size == 0:
        return None, None, None
    rh = float(np.median(sld))
    if _holds(fit, "c_rh"):
        return rh, "c_rh", 0.0
    if col.size == 0:
        return rh, None, None
    # Each file at one RH (a file over several would hold a slope).
    return rh, None, float(col[0] - sld[0])


def wall_law_draws(fit, *, velocity_um_s, rh_pct=None):
    """Draws of K(V) = p(V)/µ_slider(V) from a ``mu_differs`` fit, shape (draws, points)."""
    post, fixed, c = fit.tree["posterior"], fit.spec.fixed, fit.spec.constants
    v = np.atleast_1d(np.asarray(velocity_um_s, float))
    rh = None if rh_pct is None else np.full(v.size, float(rh_pct))
    _, p = column_friction(post, "mu_differs", velocity_um_s=v, rh_pct=rh, fixed=fixed,
                           constants=c)
    mu_s = mu_dynamic(v[None, :], None if rh is None else rh[None, :],
                      mu_ref=parameter_draws(post, fixed, "mu_ref_slider", column=True),
                      b=parameter_draws(post, fixed, "b_slider", column=True),
                      c_rh=parameter_draws(post, fixed, "c_rh_slider", column=True),
                      constants=c)
    return p / mu_s


def one_wall_law(fit, *, ci_prob, static_from_data):
    """K(V) under one wall law, how much it moves, and whether it meets the static K.

    Parameters
    ----------
    fit : FitResult
        The ``mu_differs`` fit (column product and slider law, K from the
        static data and its prior).
    ci_prob : float
    static_from_data : bool
        Whether a static Janssen file informs K (else K is its prior, the
        paper's static value).

    Returns
    -------
    summary : dict
        ``K_moves_by``: summary of (K(V_max) − K(V_min)) / log10(V_max/V_min),
        the mean change of K per decade over the column's range;
        ``moves``: its interval excludes 0; ``K``: K(V) summaries at the
        column's velocities; ``K_static``, ``K_slowest``, ``difference``
        (K_slowest − K_static), ``z``; ``static_K_consistent``; ``rh_pct``;
        ``slider_covers``: the slider was measured over the column's range
        (else µ_slider is extrapolated there).
    draws : dict
        ``velocity_um_s``, ``K`` (draws × points), ``K_static`` for the figure.
    """
    frame = fit.spec.observed["obs_column"]
    v = np.sort(frame["velocity_um_s"].dropna().unique().astype(float))
    rh, rh_slope, mismatch = evaluation_rh(fit)
    k_v = wall_law_draws(fit, velocity_um_s=v, rh_pct=rh)
    k_static = _static_draws(fit, k_v.shape[0])
    slope = (k_v[:, -1] - k_v[:, 0]) / np.log10(v[-1] / v[0])
    moves_by = _summary(slope, "K_moves_by", ci_prob)
    check = _check(k_v[:, 0], k_static, ci_prob)
    d = check["difference"]
    sv = fit.spec.observed["obs_slider"]["velocity_um_s"]
    summary = {
        "assumption": "one wall law: the column's wall friction is the slider's (level and "
                      "slope), so K(V) = p(V)/µ_slider(V)",
        "rh_pct": rh,
        "rh_slope": rh_slope,
        "rh_mismatch_pct": mismatch,
        "rh_mismatch_in_K_pct": (None if not mismatch else _mismatch_in_k(fit, v[0], rh,
                                                                           mismatch)),
        "velocity_um_s": [float(x) for x in v],
        "K": [{"velocity_um_s": float(x), **_summary(k_v[:, i], "K", ci_prob)}
              for i, x in enumerate(v)],
        "K_moves_by": moves_by,
        "moves": bool(moves_by["ci_low"] > 0 or moves_by["ci_high"] < 0),
        "K_static": {**_summary(k_static, "K_static", ci_prob),
                     "source": "data" if static_from_data else "prior"},
        "K_slowest": {"velocity_um_s": float(v[0]), **_summary(k_v[:, 0], "K", ci_prob)},
        "difference": d,
        "z": check["z"],
        "static_K_consistent": check["static_K_consistent"],
        "slider_covers": bool(sv.min() <= v[0] and v[-1] <= sv.max()),
    }
    return summary, {"velocity_um_s": v, "K": k_v, "K_static": k_static}


def _static_draws(fit, n):
    k = parameter_draws(fit.tree["posterior"], fit.spec.fixed, "K", column=True)
    return np.broadcast_to(np.asarray(k, float), (n, 1))[:, 0]


def _check(k_tie, k_static, ci_prob):
    """The static-K check on draws: K(V_tie) − K_static, its z, whether its interval
    covers 0."""
    d = _summary(k_tie - k_static, "difference", ci_prob)
    return {"difference": d, "z": float(d["mean"] / d["sd"]) if d["sd"] > 0 else 0.0,
            "static_K_consistent": bool(d["ci_low"] <= 0 <= d["ci_high"])}


def _mismatch_in_k(fit, velocity_um_s, rh, mismatch_pct):
    """What ``mismatch_pct`` of RH would be in K(V) [%] at the bundled humidity slope:
    c_rh·ΔRH over the slider's µ at the slowest column velocity (posterior mean)."""
    post, fixed, c = fit.tree["posterior"], fit.spec.fixed, fit.spec.constants
    mu = mu_dynamic(velocity_um_s, None if rh is None else rh,
                    mu_ref=parameter_draws(post, fixed, "mu_ref_slider"),
                    b=parameter_draws(post, fixed, "b_slider"), c_rh=0.0, constants=c)
    return float(100.0 * BUNDLED_C_RH * abs(mismatch_pct) / float(np.mean(mu)))


def static_tie(fit, *, velocity_um_s, ci_prob):
    """The static-K check with K(V) tied to the static K at ``velocity_um_s``.

    K(V) = p(V)/µ_slider(V) is extrapolated by the fitted log laws below the
    column's (and the slider's) measured range. Returns the check of
    :func:`one_wall_law` at that velocity (``difference``, ``z``,
    ``static_K_consistent``, ``K``), which of the two curves is extrapolated
    there, or ``{"evaluated": False, "why": ...}`` where a law's friction
    reaches 0 in some draw (the ratio has no meaning there).
    """
    rh, _, _ = evaluation_rh(fit)
    v = float(velocity_um_s)
    k_v = wall_law_draws(fit, velocity_um_s=[v], rh_pct=rh)[:, 0]
    out = {"velocity_um_s": v}
    if not np.all(np.isfinite(k_v) & (k_v > 0)):
        return {**out, "evaluated": False,
                "why": "a friction law reaches 0 there in some draws"}
    col = fit.spec.observed["obs_column"]["velocity_um_s"]
    sld = fit.spec.observed["obs_slider"]["velocity_um_s"]
    extrapolated = [name for name, frame in (("column", col), ("slider", sld))
                    if v < float(frame.min())]
    return {**out, "evaluated": True, "K": _summary(k_v, "K", ci_prob),
            **_check(k_v, _static_draws(fit, k_v.size), ci_prob),
            "extrapolated": extrapolated}
