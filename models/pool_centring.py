"""Which runs of a pooled level are centred: decided from the data, before sampling.

A run's value is sampled centred (``log θ_r ~ Normal(log m, s)``) where the run's own
rows pin it more tightly than the population spreads the runs, and non-centred
(``log θ_r = log m + s·η_r``) where they do not (Papaspiliopoulos, Roberts & Sköld
2007; Betancourt & Girolami 2015): centred, a weakly informed run and ``s`` form a
funnel; non-centred, a strongly informed run's ``η_r`` is tied to ``s`` along a ridge.

The two precisions are estimated by least squares on each row's inversion of the
level (the slider's ``log µ``, the column's and static Janssen's ``log K·µ`` from eq.
(1) inverted, the tripod's ``log tan θ``): one intercept per run and the velocity and
humidity slopes shared, so ``θ̂_r`` is the run's level and ``se_r`` its standard error
(the residual sd shared by every run, as the model's noise is). The runs' spread is
``τ̂² = var(θ̂_r) − mean(se_r²)`` (the method of moments of a random-effects model). A
run is centred when ``se_r < τ̂``.

Measured (slider runs, 2 × 500 draws after 500 tuning steps, seeds 3 and 4):

============================================  ==================  ================
runs                                           all centred         all non-centred
============================================  ==================  ================
five of 24 rows (0.130-0.150) and one of 3     0, 0 div.; ESS      7, 0 div.; ESS
rows, 3 % noise (se 0.017 < τ̂ ≈ 0.05)         895, 1065           261, 219
six of 24 rows of one level, 1 % noise         3, 4 div.; ESS 68   0, 0 div.; ESS
(τ̂ = 0)                                                            244, 481
six of 24 rows, Normal(0.140, 0.008), 1 %      0 div.; ESS 1789    73 div.; ESS 117
============================================  ==================  ================

(the per-run rule centred every run of the first and third, none of the second).
Parameters without such an inversion (the slopes, the noise terms, the stick-slip
levels) keep the rows rule of :func:`.pooling.plan_pooling`.
"""

import numpy as np

from .friction import humidity_offset, velocity_decades
from .janssen import invert_janssen

__all__ = ["level_rows", "centred_by_precision"]


def level_rows(kind, frame, constants):
    """Each row's inversion of its level on the log scale, or None for other kinds."""
    with np.errstate(divide="ignore", invalid="ignore"):
        if kind == "slider":
            return np.log(frame["mu"].to_numpy(float))
        if kind == "tripod":
            return np.log(np.tan(np.radians(frame["tilt_deg"].to_numpy(float))))
        if kind in ("column", "static_janssen"):
            return np.log(invert_janssen(frame["force_N"].to_numpy(float),
                                         frame["height_mm"].to_numpy(float) * 1e-3,
                                         direction=frame["direction"].to_numpy(float),
                                         constants=constants))
    return None


def _covariates(frame, constants):
    out = []
    if "velocity_um_s" in frame and frame["velocity_um_s"].nunique() > 1:
        out.append(velocity_decades(frame["velocity_um_s"].to_numpy(float), constants=constants))
    if "rh_pct" in frame and frame["rh_pct"].nunique() > 1:
        out.append(humidity_offset(frame["rh_pct"].to_numpy(float), constants=constants))
    return out


def centred_by_precision(kind, frame, run_of_row, runs, constants):
    """``centred`` (bool per run of ``runs``), or None where it cannot be estimated.

    Parameters
    ----------
    kind : str
        The rows' kind (:func:`level_rows`).
    frame : DataFrame
        The rows of that kind, all runs (in :func:`.model_builder.frames_by_kind` order).
    run_of_row : array of int
        Each row's run.
    runs : sequence of int
        The runs of the pooled parameter, in order.
    constants : Constants
    """
    y = level_rows(kind, frame, constants)
    if y is None:
        return None
    onehot = (np.asarray(run_of_row)[:, None] == np.asarray(runs)[None, :]).astype(float)
    X = np.column_stack([onehot, *_covariates(frame, constants)])
    ok = np.isfinite(y)
    dof = ok.sum() - X.shape[1]
    if dof < 1:
        return None
    coef, *_ = np.linalg.lstsq(X[ok], y[ok], rcond=None)
    resid = y[ok] - X[ok] @ coef
    cov = np.linalg.pinv(X[ok].T @ X[ok]) * (resid @ resid / dof)
    levels, se2 = coef[:len(runs)], np.diag(cov)[:len(runs)]
    tau2 = np.var(levels, ddof=1) - se2.mean()
    return np.sqrt(se2) < np.sqrt(max(tau2, 0.0))
