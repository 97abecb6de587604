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
velocities. It is evaluated at the slider's RH (the column's humidity slope
carries p there), at the column's measured velocities.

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
"""

import numpy as np
import xarray as xr
from janssen.models import mu_dynamic

from ..summary import summarize
from .column import column_friction, parameter_draws

__all__ = ["one_wall_law", "wall_law_draws"]


def _summary(draws, name, ci_prob):
    draws = np.asarray(draws, float).reshape(-1)
    tree = xr.DataTree.from_dict({"posterior": xr.Dataset(
        {name: xr.DataArray(draws.reshape(1, -1), dims=("chain", "draw"))})})
    out = summarize(tree, [name], ci_prob=ci_prob)[name]
    return {k: out[k] for k in ("mean", "sd", "ci_low", "ci_high")}


def _slider_rh(fit):
    frame = fit.spec.observed["obs_slider"]
    if "rh_pct" in frame and frame["rh_pct"].notna().any():
        return float(frame["rh_pct"].median())
    return None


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
    rh = _slider_rh(fit)
    k_v = wall_law_draws(fit, velocity_um_s=v, rh_pct=rh)
    n = k_v.shape[0]
    k_static = np.broadcast_to(np.asarray(parameter_draws(fit.tree["posterior"], fit.spec.fixed,
                                                          "K", column=True), float),
                               (n, 1))[:, 0]
    slope = (k_v[:, -1] - k_v[:, 0]) / np.log10(v[-1] / v[0])
    diff = k_v[:, 0] - k_static
    moves_by = _summary(slope, "K_moves_by", ci_prob)
    d = _summary(diff, "difference", ci_prob)
    sv = fit.spec.observed["obs_slider"]["velocity_um_s"]
    summary = {
        "assumption": "one wall law: the column's wall friction is the slider's (level and "
                      "slope), so K(V) = p(V)/µ_slider(V)",
        "rh_pct": rh,
        "velocity_um_s": [float(x) for x in v],
        "K": [{"velocity_um_s": float(x), **_summary(k_v[:, i], "K", ci_prob)}
              for i, x in enumerate(v)],
        "K_moves_by": moves_by,
        "moves": bool(moves_by["ci_low"] > 0 or moves_by["ci_high"] < 0),
        "K_static": {**_summary(k_static, "K_static", ci_prob),
                     "source": "data" if static_from_data else "prior"},
        "K_slowest": {"velocity_um_s": float(v[0]), **_summary(k_v[:, 0], "K", ci_prob)},
        "difference": d,
        "z": float(d["mean"] / d["sd"]) if d["sd"] > 0 else 0.0,
        "static_K_consistent": bool(d["ci_low"] <= 0 <= d["ci_high"]),
        "slider_covers": bool(sv.min() <= v[0] and v[-1] <= sv.max()),
    }
    return summary, {"velocity_um_s": v, "K": k_v, "K_static": k_static}
