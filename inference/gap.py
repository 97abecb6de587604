"""``janssen gap``: does the column's weaker velocity strengthening come from K or from µ?

The slider measures the wall friction directly and strengthens by
b_slider ≈ 2.7·10⁻² per decade; the column, read through the Janssen force
with K held constant, by b_col ≈ 1.2·10⁻² (Ovarlez, Kolb & Clément; DESIGN.md
§1, §4). Three models are fitted to the same joint data (column + slider, and
the tripod / static Janssen data on K, when given), see
:data:`janssen.models.scenes.COLUMN_LAWS`:

==============  ============================================================
``shared``      K constant, the column's wall friction is the slider's law
                (one b, the slider's humidity slope), with its own level
``K_moves``     the column's wall friction is the slider's law and
                K(V) = K + κ·log10(V/V_ref)
``mu_differs``  K constant, the column has its own b_col
==============  ============================================================

What is reported, and how:

- ``delta_b = b_slider − b_col`` per posterior draw of ``mu_differs`` (the
  paper's definition: b_col with K held constant), and κ from ``K_moves``;
- PSIS-LOO of each model on the *joint* pointwise log-likelihood: the
  observed variables (``obs_column``, ``obs_slider``, ``obs_tripod``,
  ``obs_static_janssen``) are concatenated, in that sorted order, into one
  variable ``joint`` with one entry per measured row, so that leaving one
  out means leaving one measurement out, whatever its file
  (:func:`joint_log_likelihood`). Rows with a Pareto k above arviz's
  ``good_k`` are corrected by moment matching (Paananen et al. 2021,
  :func:`arviz.loo_moment_match`) with the model's own log density; the
  largest k before and after is reported. Stacking weights come from
  :func:`arviz.compare` (Yao et al. 2018);
- two models are told apart when their elpd differs by more than
  :data:`SEPARATION_SE` standard errors *of the difference* (pointwise, as
  :func:`arviz.compare` computes ``dse``) and by at least
  :data:`SEPARATION_MIN_ELPD` (below which arviz itself flags the
  difference as unreliable);
- prior sensitivity by refitting: the prior sd of K and of κ is multiplied
  by 3 and by 1/3 (:data:`DEFAULT_SENSITIVITY`), the models holding that
  parameter are refitted, and delta_b, κ, the comparison and the verdict
  are recomputed. (arviz's power-scaling ``psense`` is not used: half of
  these models' prior is a ``pm.Potential`` on the products K·µ, which
  ``pm.compute_log_prior`` does not see.)

The verdict separates two questions: *is there a gap* (delta_b's interval
excludes 0 and the shared model loses the comparison), and *do the data say
whether K or µ causes it*. K and µ enter the column force only as the
product K·µ(V), so ``K_moves`` and ``mu_differs`` predict the column nearly
alike; the split comes from the slider and static data, from the priors, and
from two weak structural signals: the curvature of (K + κ d)(µ + b d) over
many decades, and, when the column spans several RH, the fact that K(V)
multiplies the humidity term as well. When the two are within the
separation rule the verdict says "the data cannot separate these".
"""

import json
import math
import textwrap
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import DiagnosticsFailed, InputError, UsageError

__all__ = [
    "GAP_LAWS",
    "STATIC_KINDS",
    "DEFAULT_SENSITIVITY",
    "SEPARATION_SE",
    "SEPARATION_MIN_ELPD",
    "GapResult",
    "classify",
    "joint_log_likelihood",
    "joint_loo",
    "elpd_difference",
    "distinct",
    "decide",
    "scaled_prior",
    "column_friction",
    "run_gap",
    "gap_json",
    "format_report",
    "write_gap_outputs",
    "command_gap",
]

#: The competing column laws, in the order they are reported.
GAP_LAWS = ("shared", "K_moves", "mu_differs")

#: File kinds that may accompany the column and the slider (information on K).
STATIC_KINDS = ("tripod", "static_janssen")

#: Prior sensitivity: (parameter, factor on its prior sd), each a set of refits.
DEFAULT_SENSITIVITY = (("K", 3.0), ("K", 1 / 3), ("kappa", 3.0), ("kappa", 1 / 3))

#: Two elpds differ when |Δelpd| exceeds this many standard errors of Δ ...
SEPARATION_SE = 2.0
#: ... and is at least this large (arviz flags |Δelpd| < 4 as "similar predictions").
SEPARATION_MIN_ELPD = 4.0

_SAMPLE_DIMS = ("chain", "draw")


@dataclass
class GapResult:
    """Everything :func:`run_gap` found.

    Attributes
    ----------
    fits : dict
        ``{law: FitResult}`` for the laws of :data:`GAP_LAWS`.
    loo : dict
        ``{law: dict}``: elpd_loo, se, p_loo, weight, max_pareto_k (after
        moment matching), max_pareto_k_psis, n_high_k, good_k,
        moment_matched (rows corrected), elpd_diff and dse against the best.
    differences : dict
        ``shared_vs_best`` and ``K_moves_vs_mu_differs``: elpd difference
        (first minus second) and its standard error.
    delta_b, b_slider, b_col, kappa : dict
        Posterior summaries (mean, sd, ci_low, ci_high, ess_bulk, r_hat).
    findings : dict
        The decisions behind the verdict (see :func:`decide`).
    sensitivity : dict
        Refits under scaled priors (see :func:`run_gap`).
    verdict : str
        The answer in words.
    notes : list of str
        Humidity, the information on K, LOO reliability.
    ci_prob : float
    inputs : list of str
    timing : dict
    """

    fits: dict
    loo: dict
    differences: dict
    delta_b: dict
    b_slider: dict
    b_col: dict
    kappa: dict
    findings: dict
    sensitivity: dict
    verdict: str
    notes: list = field(default_factory=list)
    ci_prob: float = 0.94
    inputs: list = field(default_factory=list)
    timing: dict = field(default_factory=dict)


# ---------------------------------------------------------------------------
# inputs
# ---------------------------------------------------------------------------


def classify(datasets) -> dict:
    """Sort datasets into ``column``, ``slider`` and ``static`` lists.

    Raises
    ------
    UsageError
        No column or no slider file, a file of another kind (stick-slip,
        trace, static only), or a column or slider at a single velocity.
    """
    groups = {"column": [], "slider": [], "static": []}
    for ds in datasets:
        if ds.kind in ("column", "slider"):
            groups[ds.kind].append(ds)
        elif ds.kind in STATIC_KINDS:
            groups["static"].append(ds)
        else:
            raise UsageError(f"{ds.path}: a {ds.kind} file; janssen gap takes a column file, "
                             "a slider file and optionally tripod / static Janssen files")
    for kind in ("column", "slider"):
        if not groups[kind]:
            raise UsageError(f"janssen gap needs a {kind} file (COLUMN.csv SLIDER.csv "
                             "[STATIC.csv ...])")
        for ds in groups[kind]:
            if not ds.varies("velocity_um_s"):
                raise InputError(f"the {kind} data are at one velocity; the gap compares "
                                 "velocity strengthening and needs several",
                                 file=ds.path, column="velocity_um_s")
    return groups


# ---------------------------------------------------------------------------
# LOO on the joint pointwise log-likelihood
# ---------------------------------------------------------------------------


def joint_log_likelihood(tree):
    """A DataTree whose ``log_likelihood`` holds one variable ``joint``.

    The observed variables of ``tree["log_likelihood"]`` are concatenated in
    sorted name order along a new dimension ``observation`` (one entry per
    measured row); the posterior is carried along (for the relative
    efficiency of PSIS).
    """
    import xarray as xr

    ll = tree["log_likelihood"].to_dataset()
    parts = []
    for name in sorted(ll.data_vars):
        da = ll[name]
        (obs_dim,) = [d for d in da.dims if d not in _SAMPLE_DIMS]
        parts.append(da.rename({obs_dim: "observation"}).drop_vars("observation"))
    joint = xr.concat(parts, dim="observation").transpose(*_SAMPLE_DIMS, "observation")
    return xr.DataTree.from_dict({"posterior": tree["posterior"].to_dataset(),
                                  "log_likelihood": xr.Dataset({"joint": joint})})


def _moment_match_functions(spec, tree, names):
    """Unconstrained draws and the two batched functions moment matching needs.

    Built by hand rather than by ``arviz``'s PyMC helper, which refuses
    models with a ``pm.Potential``: here the Potentials are prior terms (the
    K·µ reparameterisation) and belong in the log density, which
    ``model.logp()`` includes.
    """
    import pytensor
    import pytensor.tensor as pt
    import xarray as xr
    from pytensor.graph.replace import vectorize_graph

    model = spec.model
    value_vars = list(model.value_vars)
    post = tree["posterior"].to_dataset().transpose(*_SAMPLE_DIMS, ...)
    columns = []
    for v in value_vars:
        rv = model.values_to_rvs[v]
        draws = np.asarray(post[rv.name], dtype=float)
        transform = model.rvs_to_transforms.get(rv)
        if transform is not None:
            x = pt.dmatrix()
            forward = pytensor.function([x], transform.forward(x, *rv.owner.inputs))
            draws = np.asarray(forward(draws))
        columns.append(draws)
    upars = xr.DataArray(np.stack(columns, axis=-1), dims=(*_SAMPLE_DIMS, "upar"),
                         coords={"upar": [v.name for v in value_vars]})
    q = pt.dmatrix("q")
    replace = {v: q[:, i] for i, v in enumerate(value_vars)}
    logp = vectorize_graph(model.logp(jacobian=True, sum=True), replace)
    terms = vectorize_graph(model.logp(vars=[model[n] for n in names], sum=False), replace)
    loglik = pt.concatenate([t.reshape((q.shape[0], -1)) for t in terms], axis=1)
    f_logp, f_loglik = pytensor.function([q], logp), pytensor.function([q], loglik)

    def flat(u):
        u = u.transpose(*_SAMPLE_DIMS, ...)
        return u, np.ascontiguousarray(u.values.reshape(-1, u.shape[-1]))

    def log_prob(u):
        u, x = flat(u)
        return xr.DataArray(f_logp(x).reshape(u.shape[:2]), dims=_SAMPLE_DIMS)

    def log_lik_i(u, i):
        u, x = flat(u)
        return xr.DataArray(f_loglik(x)[:, int(i)].reshape(u.shape[:2]), dims=_SAMPLE_DIMS)

    return upars, log_prob, log_lik_i


def joint_loo(result, *, moment_match=True):
    """PSIS-LOO of a fit on its joint pointwise log-likelihood.

    Parameters
    ----------
    result : FitResult
    moment_match : bool
        Correct rows whose Pareto k exceeds ``good_k`` by moment matching.

    Returns
    -------
    elpd : arviz ELPDData
        With pointwise ``elpd_i`` and ``pareto_k``.
    info : dict
        elpd_loo, se, p_loo, max_pareto_k, max_pareto_k_psis, n_high_k,
        good_k, moment_matched, and ``moment_match_error`` if it failed.
    """
    import arviz as az

    tree = joint_log_likelihood(result.tree)
    with warnings.catch_warnings():
        # arviz warns about high k (and moment matching about what it could not fix)
        # on stderr; the counts and the largest k are reported with the result instead.
        warnings.simplefilter("ignore", UserWarning)
        warnings.filterwarnings("ignore", message="overflow encountered in exp")
        elpd = az.loo(tree, pointwise=True, var_name="joint")
        k_psis = np.asarray(elpd.pareto_k)
        info = {"max_pareto_k_psis": float(k_psis.max()), "moment_matched": 0}
        high = int((k_psis > elpd.good_k).sum())
        if moment_match and high:
            names = sorted(result.tree["log_likelihood"].data_vars)
            try:
                upars, log_prob, log_lik_i = _moment_match_functions(result.spec,
                                                                     result.tree, names)
                elpd = az.loo_moment_match(tree, elpd, log_prob_upars_fn=log_prob,
                                           log_lik_i_upars_fn=log_lik_i, upars=upars,
                                           var_name="joint", pointwise=True)
                info["moment_matched"] = high
            except Exception as err:  # keep the PSIS estimate, say why
                info["moment_match_error"] = f"{type(err).__name__}: {err}"
    k = np.asarray(elpd.pareto_k)
    info.update(elpd_loo=float(elpd.elpd), se=float(elpd.se), p_loo=float(elpd.p),
                max_pareto_k=float(k.max()), n_high_k=int((k > elpd.good_k).sum()),
                good_k=float(elpd.good_k), n_observations=int(k.size))
    return elpd, info


def elpd_difference(a, b) -> dict:
    """``elpd(a) − elpd(b)`` and its standard error ``sqrt(n · var(Δ_i))``.

    The pointwise form of :func:`arviz.compare`'s ``dse``: the models share
    their observations, so the error of the difference is much smaller than
    either model's own se.
    """
    d = np.asarray(a.elpd_i).ravel() - np.asarray(b.elpd_i).ravel()
    return {"elpd_diff": float(d.sum()), "se": float(math.sqrt(d.size * d.var()))}


def distinct(diff: dict) -> bool:
    """Whether an elpd difference tells two models apart (module docstring rule)."""
    return (abs(diff["elpd_diff"]) > SEPARATION_SE * diff["se"]
            and abs(diff["elpd_diff"]) >= SEPARATION_MIN_ELPD)


def _compare(elpds, infos):
    """Stacking weights and differences against the best model, into ``infos``."""
    import arviz as az

    table = az.compare(elpds, method="stacking", round_to="none")
    for law in elpds:
        infos[law].update(weight=float(table.loc[law, "weight"]),
                          elpd_diff=float(table.loc[law, "elpd_diff"]),
                          dse=float(table.loc[law, "dse"]))
    best = max(("K_moves", "mu_differs"), key=lambda law: infos[law]["elpd_loo"])
    return {"shared_vs_best": {**elpd_difference(elpds["shared"], elpds[best]),
                               "best": best},
            "K_moves_vs_mu_differs": elpd_difference(elpds["K_moves"], elpds["mu_differs"])}


# ---------------------------------------------------------------------------
# decisions and words
# ---------------------------------------------------------------------------


def decide(delta_b: dict, differences: dict) -> dict:
    """The decisions behind the verdict.

    Parameters
    ----------
    delta_b : dict
        Summary of b_slider − b_col (``ci_low``, ``ci_high``).
    differences : dict
        As :attr:`GapResult.differences`.

    Returns
    -------
    dict
        ``delta_b_excludes_0``; ``shared_loses`` (the shared model's elpd is
        distinctly below the better of the other two); ``status``: ``gap``
        (both), ``no gap`` (neither) or ``inconclusive``; ``separable``
        (K_moves and mu_differs distinct); ``favoured``: the better of the
        two when separable, else None.
    """
    excludes = delta_b["ci_low"] > 0 or delta_b["ci_high"] < 0
    s = differences["shared_vs_best"]
    loses = s["elpd_diff"] < 0 and distinct(s)
    status = "gap" if excludes and loses else "no gap" if not (excludes or loses) \
        else "inconclusive"
    km = differences["K_moves_vs_mu_differs"]
    separable = distinct(km)
    favoured = ("K_moves" if km["elpd_diff"] > 0 else "mu_differs") if separable else None
    return {"delta_b_excludes_0": bool(excludes), "shared_loses": bool(loses),
            "status": status, "separable": bool(separable), "favoured": favoured}


def _label(findings) -> str:
    """A short form of the verdict, for the sensitivity table."""
    if findings["status"] != "gap":
        return findings["status"]
    if findings["favoured"]:
        return f"gap; favours {findings['favoured']}"
    return "gap; cannot separate K and µ"


def _summ(s) -> str:
    return f"{s['mean']:.4f} ± {s['sd']:.4f}"


def _verdict(result_parts, findings, sensitivity_sentence, *, rh_signal=False) -> str:
    db, bs, bc, kap, diffs, ci = result_parts
    pct = f"{100 * ci:g}%"
    s, km = diffs["shared_vs_best"], diffs["K_moves_vs_mu_differs"]
    gap_numbers = (f"delta_b = b_slider − b_col = {_summ(db)} ({pct} interval "
                   f"{db['ci_low']:.4f} to {db['ci_high']:.4f}; b_slider = {_summ(bs)}, "
                   f"b_col = {_summ(bc)} with K constant)")
    shared_words = (f"the shared model's elpd is {s['elpd_diff']:+.1f} ± {s['se']:.1f} "
                    f"against {s['best']}")
    if findings["status"] == "gap":
        first = (f"There is a gap: {gap_numbers}, and the shared model loses the LOO "
                 f"comparison ({shared_words}).")
    elif findings["status"] == "no gap":
        first = (f"No gap: {gap_numbers}; the interval covers 0 and the shared model is not "
                 f"beaten ({shared_words}). The column strengthens like the slider, so "
                 "there is nothing for K(V) or a column-specific µ to explain.")
        return " ".join([first, sensitivity_sentence]).strip()
    else:
        which = ("delta_b's interval excludes 0 but the shared model is not clearly beaten"
                 if findings["delta_b_excludes_0"] else
                 "the shared model loses but delta_b's interval covers 0")
        first = f"Inconclusive about the gap: {which} ({gap_numbers}; {shared_words})."
    km_words = (f"elpd(K_moves) − elpd(mu_differs) = {km['elpd_diff']:+.1f} ± "
                f"{km['se']:.1f}")
    kappa_words = f"κ = {_summ(kap)} per decade in K_moves"
    structure = ("the curvature of K(V)·µ(V) over the velocities measured"
                 + (" and the change of the column's velocity slope with RH" if rh_signal
                    else ""))
    if findings["separable"]:
        other = "mu_differs" if findings["favoured"] == "K_moves" else "K_moves"
        second = (f"K or µ: the data favour {findings['favoured']} over {other} "
                  f"({km_words}, more than {SEPARATION_SE:g} standard errors of the "
                  f"difference; {kappa_words}). K and µ enter the column force only as a "
                  f"product, so this rests on {structure}, which the two models predict "
                  "differently, and on the slider and static data and the priors; it holds "
                  "only as far as those model forms do.")
    else:
        better = "K_moves" if km["elpd_diff"] > 0 else "mu_differs"
        why = (f"within {SEPARATION_SE:g} standard errors of the difference"
               if abs(km["elpd_diff"]) <= SEPARATION_SE * km["se"] else
               f"below the {SEPARATION_MIN_ELPD:g} at which an elpd difference is reliable")
        lean = (f"; a lean towards {better}, not a separation"
                if abs(km["elpd_diff"]) > km["se"] else "")
        second = (f"K or µ: the data cannot separate these ({km_words}, {why}{lean}; "
                  f"{kappa_words}). K and µ enter the column force only as the product "
                  "K·µ, so a K that changes with V and a column friction with its own b "
                  "predict the column nearly alike; the split comes from the slider and "
                  f"static data, the priors and only weakly from {structure}.")
    return " ".join([first, second, sensitivity_sentence]).strip()


def _humidity_note(groups) -> str:
    col = _rh_values(groups["column"])
    sld = _rh_values(groups["slider"])
    rng = lambda v: f"{min(v):g}–{max(v):g} %" if len(v) > 1 else f"{v[0]:g} %"  # noqa: E731
    if len(col) <= 1:
        return (f"Humidity: the column data are at one RH ({rng(col) if col else 'not given'}), "
                "so no humidity slope enters the comparison.")
    if len(sld) > 1:
        return (f"Humidity: column (RH {rng(col)}) and slider (RH {rng(sld)}) span several RH; "
                "all three models give the column the slider's humidity slope c_rh_slider "
                "and hold K independent of RH (the paper's argument that humidity acts on "
                "µ, K being unchanged by humidity; here an assumption, not a result).")
    return (f"Humidity: the column spans RH {rng(col)}, the slider one RH "
            f"({rng(sld) if sld else 'not given'}), so the column's humidity slope c_rh is "
            "fitted from the column in each model and K is held independent of RH (the "
            "paper's argument that K is unchanged by humidity). In K_moves K(V) multiplies "
            "the humidity term too, so the velocity slope of K·µ grows with RH, while in "
            "mu_differs it is K·b_col at every RH: column data over several RH therefore "
            "carry some signal that separates the two, valid only if b_col and κ themselves "
            "do not depend on RH.")


def _rh_values(datasets):
    values = set()
    for ds in datasets:
        if ds.has("rh_pct"):
            values.update(float(v) for v in ds.frame["rh_pct"].dropna().unique())
    return sorted(values)


def _k_note(groups, fits) -> str:
    k = fits["mu_differs"].summary.get("K")
    prior = fits["mu_differs"].spec.priors.get("K")
    if k is None:
        return "K is fixed (--set K=...)."
    if not groups["static"]:
        return (f"No tripod or static Janssen file: K rests on its prior ({prior}); the column "
                f"measures only K·µ (K = {_summ(k)} in mu_differs).")
    kinds = sorted({ds.kind for ds in groups["static"]})
    note = (f"K is informed by the {' and '.join(kinds)} data as well as its prior ({prior}): "
            f"K = {_summ(k)} in mu_differs.")
    if "static_janssen" in kinds:
        v_ref = fits["K_moves"].spec.constants.v_ref_um_s
        note += (f" In K_moves the static K is taken as K(V_ref = {v_ref:g} µm/s), the "
                 "anchor of K + κ·log10(V/V_ref).")
    return note


def _loo_note(loo) -> str | None:
    bad = [f"{law} ({info['n_high_k']} rows, k up to {info['max_pareto_k']:.2f})"
           for law, info in loo.items() if info["n_high_k"]]
    fixed = [f"{law} ({info['moment_matched']} rows, k {info['max_pareto_k_psis']:.2f} → "
             f"{info['max_pareto_k']:.2f})" for law, info in loo.items()
             if info["moment_matched"]]
    notes = []
    if fixed:
        notes.append("LOO: rows with high Pareto k corrected by moment matching in "
                     + "; ".join(fixed) + ".")
    if bad:
        notes.append("LOO is unreliable (Pareto k above good_k) in " + "; ".join(bad)
                     + ": read those elpds as rough.")
    return " ".join(notes) or None


# ---------------------------------------------------------------------------
# priors for the sensitivity refits
# ---------------------------------------------------------------------------


def scaled_prior(prior, factor):
    """``prior`` with its spread multiplied by ``factor`` (location kept).

    Scales ``sigma`` (Normal, StudentT, TruncatedNormal, HalfNormal,
    LogNormal), ``beta`` (HalfCauchy) or the width of a Uniform about its
    centre (a lower bound at or above 0 stays so). Returns None for a family
    without a spread parameter (Gamma, Exponential), which the sensitivity
    analysis then skips.
    """
    from janssen.models.priors import Prior

    args = dict(prior.args)
    if "sigma" in args:
        args["sigma"] = args["sigma"] * factor
    elif prior.dist == "HalfCauchy":
        args["beta"] = args["beta"] * factor
    elif prior.dist == "Uniform":
        c, h = 0.5 * (args["lower"] + args["upper"]), 0.5 * (args["upper"] - args["lower"])
        lower = c - factor * h
        if prior.positive:
            lower = max(lower, 0.0)
        args.update(lower=lower, upper=c + factor * h)
    else:
        return None
    return Prior(prior.dist, args)


def _factor_text(factor) -> str:
    inverse = 1 / factor
    if factor < 1 and abs(inverse - round(inverse)) < 1e-9:
        return f"1/{round(inverse)}"
    return f"{factor:g}"


# ---------------------------------------------------------------------------
# the friction the column sees, per posterior draw (for figures and checks)
# ---------------------------------------------------------------------------


def column_friction(posterior, law, *, velocity_um_s, rh_pct=None, fixed=None,
                    constants=None):
    """``K(V)·µ(V, RH) / K`` of the column under ``law``, per posterior draw.

    Evaluates :func:`janssen.models.scenes.column_product`, the same function
    the model is built from, on posterior draws (``tests/test_gap.py`` checks
    it against the model's log-likelihood):

    - ``shared``: ``µ = µd_ref + b_slider·d + c·ΔRH``;
    - ``K_moves``: ``(1 + κ d / K)·(µd_ref + b_slider·d + c·ΔRH)``;
    - ``mu_differs``: ``µd_ref + b_col·d + c·ΔRH``;

    with ``d = log10(V/V_ref)``, ``ΔRH = RH − RH_ref`` and ``c`` the column's
    ``c_rh`` if the model holds it, else the slider's ``c_rh_slider``, else 0.
    Divided by the constant K this is the column's µ on the paper's Fig. 3a
    (p(V)/K).

    Parameters
    ----------
    posterior : xarray.Dataset
        Posterior of a fit with ``column_law=law``.
    law : str
        One of :data:`GAP_LAWS`.
    velocity_um_s, rh_pct : array_like
        Where to evaluate (broadcast together); ``rh_pct`` None means RH_ref.
    fixed : dict, optional
        Values of parameters fixed in the fit (absent from the posterior).
    constants : Constants, optional

    Returns
    -------
    mu : ndarray, shape (draws, points)
    p : ndarray, shape (draws, points)
        ``K(V)·µ(V, RH)``, the product the Janssen force sees.
    """
    from janssen.models import PAPER
    from janssen.models.scenes import column_product

    c = constants or PAPER

    def draws(name):
        return _parameter(posterior, fixed, name, column=True)

    v = np.atleast_1d(np.asarray(velocity_um_s, float))[None, :]
    rh = None if rh_pct is None else np.atleast_1d(np.asarray(rh_pct, float))[None, :]
    c_rh = draws("c_rh") if _holds(posterior, fixed, "c_rh") else draws("c_rh_slider")
    b = draws("b_col") if law == "mu_differs" else draws("b_slider")
    K = draws("K")
    p = column_product(K=K, mu_ref=draws("mu_d_ref"), decades=np.log10(v / c.v_ref_um_s),
                       d_rh=0.0 if rh is None else rh - c.rh_ref_pct, b=b, c_rh=c_rh,
                       kappa=draws("kappa") if law == "K_moves" else 0.0)
    p = np.broadcast_to(p, np.broadcast_shapes(np.shape(p), np.shape(K), v.shape))
    return p / K, p


def _holds(posterior, fixed, name) -> bool:
    return name in posterior or name in (fixed or {})


def _parameter(posterior, fixed, name, *, column=False):
    """Draws of ``name`` (as a (draws, 1) column if asked), its fixed value, or 0."""
    if name in posterior:
        da = posterior[name]
        return np.asarray(da, float).reshape(-1, 1) if column else da
    return float((fixed or {}).get(name, 0.0))


# ---------------------------------------------------------------------------
# the analysis
# ---------------------------------------------------------------------------


def _for_law(values, held, products=()):
    return {k: v for k, v in values.items() if k in held or k in products}


def _check_names(datasets, priors, fixed):
    from janssen.models.scenes import PRODUCTS, held_parameters

    held = {law: held_parameters(datasets, column_law=law) for law in GAP_LAWS}
    every = set().union(*held.values())
    for name in priors:
        if name not in every:
            raise UsageError(f"--prior {name}: not a parameter of the gap models (they hold "
                             f"{', '.join(sorted(every))})")
    for name in fixed:
        if name not in every and name not in PRODUCTS.values():
            raise UsageError(f"--set {name}: not a parameter of the gap models (they hold "
                             f"{', '.join(sorted(every))})")
    return held


def _summary_of(draws, name, ci_prob):
    import xarray as xr

    from .summary import summarize

    tree = xr.DataTree.from_dict({"posterior": xr.Dataset({name: draws})})
    return summarize(tree, [name], ci_prob=ci_prob)[name]


def _quantity(fit, name, ci_prob):
    """Posterior summary of ``name``, or a point summary if it was fixed."""
    if name in fit.summary:
        return fit.summary[name]
    value = float(fit.spec.fixed.get(name, 0.0))
    return {"mean": value, "sd": 0.0, "ci_low": value, "ci_high": value, "ess_bulk": None,
            "r_hat": None, "fixed": True}


def _gap_quantities(fits, ci_prob):
    f = fits["mu_differs"]
    post, fixed = f.tree["posterior"], f.spec.fixed
    if "b_col" in post or "b_slider" in post:
        delta_b = _summary_of(_parameter(post, fixed, "b_slider")
                              - _parameter(post, fixed, "b_col"), "delta_b", ci_prob)
    else:
        value = float(fixed.get("b_slider", 0.0)) - float(fixed.get("b_col", 0.0))
        delta_b = {"mean": value, "sd": 0.0, "ci_low": value, "ci_high": value,
                   "ess_bulk": None, "r_hat": None, "fixed": True}
    return (delta_b, _quantity(f, "b_slider", ci_prob), _quantity(f, "b_col", ci_prob),
            _quantity(fits["K_moves"], "kappa", ci_prob))


def _fit_laws(datasets, laws, held, kw, priors, fixed):
    from .fitting import fit

    return {law: fit(datasets, column_law=law, priors=_for_law(priors, held[law]),
                     fixed=_for_law(fixed, held[law], _product_names()), **kw)
            for law in laws}


def _product_names():
    from janssen.models.scenes import PRODUCTS

    return tuple(PRODUCTS.values())


def _evaluate(fits, loo_cache, ci_prob, moment_match):
    """LOO, comparison, gap quantities and findings of a set of fits."""
    elpds, infos = {}, {}
    for law in GAP_LAWS:
        # Reuse the LOO of a fit already evaluated (the base fits, in the sensitivity
        # runs); the cache holds the fit itself, so its id cannot be reused meanwhile.
        cached = loo_cache.get(law)
        if cached is None or cached[0] is not fits[law]:
            cached = (fits[law], *joint_loo(fits[law], moment_match=moment_match))
            loo_cache.setdefault(law, cached)
        _, elpds[law], info = cached
        infos[law] = dict(info)
    differences = _compare(elpds, infos)
    delta_b, b_slider, b_col, kappa = _gap_quantities(fits, ci_prob)
    return infos, differences, (delta_b, b_slider, b_col, kappa), decide(delta_b, differences)


def _sensitivity(datasets, settings, base, held, kw, priors, fixed, loo_cache, ci_prob,
                 moment_match, reference):
    from janssen.models.priors import prior_for

    out, skipped = {}, []
    ref_db, ref_kappa, ref_label = reference
    for name, factor in settings:
        key = f"{name}_sd_x{_factor_text(factor)}"
        laws = [law for law in GAP_LAWS if name in held[law]]
        if name in fixed or not laws:
            skipped.append(f"{key} (the models do not sample {name})")
            continue
        prior = scaled_prior(prior_for(name, priors), factor)
        if prior is None:
            skipped.append(f"{key} (prior {prior_for(name, priors)} has no spread to scale)")
            continue
        refits = _fit_laws(datasets, laws, held, kw, {**priors, name: prior}, fixed)
        fits = {**base, **refits}
        infos, differences, (db, _, _, kappa), findings = _evaluate(fits, loo_cache, ci_prob,
                                                                    moment_match)
        out[key] = {
            "parameter": name, "factor": factor, "prior": str(prior), "refit": laws,
            "delta_b": db, "kappa": kappa,
            "shift_sd": {"delta_b": _shift(db, ref_db), "kappa": _shift(kappa, ref_kappa)},
            "models": {law: {k: infos[law][k] for k in ("elpd_loo", "se", "weight")}
                       for law in GAP_LAWS},
            "differences": differences, "findings": findings, "verdict": _label(findings),
            "diagnostics_ok": all(f.diagnostics["ok"] for f in refits.values()),
            "max_pareto_k": max(infos[law]["max_pareto_k"] for law in GAP_LAWS),
            "loo_reliable": not any(infos[law]["n_high_k"] for law in GAP_LAWS),
        }
    changed = [k for k, v in out.items() if v["verdict"] != ref_label]
    return {"method": "refit with the prior sd scaled (models holding the parameter refitted)",
            "base_verdict": ref_label, "settings": out, "changed": changed,
            "stable": not changed, "skipped": skipped}


def _shift(new, ref) -> float:
    """Change of a posterior mean in units of the reference posterior sd (0 if fixed)."""
    return (new["mean"] - ref["mean"]) / ref["sd"] if ref["sd"] else 0.0


def _sensitivity_sentence(sens) -> str:
    if not sens["settings"]:
        return ""
    names = ", ".join(f"{v['parameter']} prior sd ×{_factor_text(v['factor'])}"
                      for v in sens["settings"].values())
    shift_db = max(abs(v["shift_sd"]["delta_b"]) for v in sens["settings"].values())
    shift_k = max(abs(v["shift_sd"]["kappa"]) for v in sens["settings"].values())
    moves = (f"delta_b moves by at most {shift_db:.2g} and κ by at most {shift_k:.2g} of "
             "their posterior sds")
    if sens["stable"]:
        return f"Prior sensitivity: the verdict is the same under {names}; {moves}."
    changes = "; ".join(
        f"{k}: {sens['settings'][k]['verdict']}"
        + ("" if sens["settings"][k]["loo_reliable"] else
           f", with unreliable LOO (Pareto k up to {sens['settings'][k]['max_pareto_k']:.2f})")
        for k in sens["changed"])
    return (f"Prior sensitivity: the verdict changes with the prior ({changes}); {moves}. "
            "Read the verdict as resting on the priors there.")


def run_gap(datasets, *, engine="nuts", draws=1000, tune=None, chains=2, seed=0,
            priors=None, fixed=None, constants=None, ci_prob=0.94,
            sensitivity=DEFAULT_SENSITIVITY, moment_match=True) -> GapResult:
    """Fit shared, K_moves and mu_differs to the same data and compare them.

    Parameters
    ----------
    datasets : list of Dataset
        A column file (several velocities), a slider file (several
        velocities), and optionally tripod and static Janssen files.
    engine, draws, tune, chains, seed, ci_prob
        As for :func:`janssen.inference.fitting.fit`, used for every fit.
    priors, fixed : dict, optional
        Prior overrides and fixed values; each model gets those of the
        parameters it holds.
    constants : Constants, optional
    sensitivity : sequence of (str, float)
        (parameter, factor on its prior sd) settings; each refits the models
        holding the parameter. ``()`` skips the sensitivity analysis.
    moment_match : bool
        Correct high-Pareto-k rows of LOO by moment matching.

    Returns
    -------
    GapResult
    """
    from janssen.models.constants import PAPER

    start = time.perf_counter()
    groups = classify(datasets)
    priors, fixed = dict(priors or {}), dict(fixed or {})
    held = _check_names(datasets, priors, fixed)
    kw = dict(engine=engine, draws=draws, tune=tune, chains=chains, seed=seed,
              constants=constants or PAPER, ci_prob=ci_prob)
    fits = _fit_laws(datasets, GAP_LAWS, held, kw, priors, fixed)
    loo_cache = {}
    infos, differences, (db, bs, bc, kappa), findings = _evaluate(fits, loo_cache, ci_prob,
                                                                  moment_match)
    sens = _sensitivity(datasets, sensitivity, fits, held, kw, priors, fixed, loo_cache,
                        ci_prob, moment_match, (db, kappa, _label(findings)))
    notes = [_humidity_note(groups), _k_note(groups, fits)]
    notes += [n for n in [_loo_note(infos)] if n]
    notes += [f"Sensitivity skipped: {s}." for s in sens["skipped"]]
    bad = [law for law, f in fits.items() if not f.diagnostics["ok"]]
    if bad:
        notes.append(f"Sampling diagnostics failed for {', '.join(bad)}; rerun with more "
                     "--draws/--tune before trusting those numbers.")
    rh_signal = len(_rh_values(groups["column"])) > 1
    verdict = _verdict((db, bs, bc, kappa, differences, ci_prob), findings,
                       _sensitivity_sentence(sens), rh_signal=rh_signal)
    return GapResult(fits=fits, loo=infos, differences=differences, delta_b=db, b_slider=bs,
                     b_col=bc, kappa=kappa, findings=findings, sensitivity=sens,
                     verdict=verdict, notes=notes, ci_prob=ci_prob,
                     inputs=[str(ds.path) for ds in datasets],
                     timing={"wall_s": time.perf_counter() - start})


# ---------------------------------------------------------------------------
# outputs
# ---------------------------------------------------------------------------

_MODEL_KEYS = ("elpd_loo", "se", "weight", "p_loo", "elpd_diff", "dse", "max_pareto_k",
               "max_pareto_k_psis", "n_high_k", "good_k", "moment_matched", "n_observations")


def gap_json(result: GapResult) -> dict:
    """The JSON object of DESIGN.md §6 for ``janssen gap`` (plus context keys)."""
    any_fit = result.fits["mu_differs"]
    return {
        "delta_b": result.delta_b,
        "kappa": result.kappa,
        "models": {law: {**{k: result.loo[law][k] for k in _MODEL_KEYS if k in result.loo[law]},
                         "diagnostics": result.fits[law].diagnostics,
                         "parameters": result.fits[law].summary}
                   for law in GAP_LAWS},
        "sensitivity": result.sensitivity,
        "verdict": result.verdict,
        "findings": result.findings,
        "differences": result.differences,
        "b_slider": result.b_slider,
        "b_col": result.b_col,
        "notes": result.notes,
        "loo": {"method": "PSIS-LOO on the joint pointwise log-likelihood (all observed "
                          "variables concatenated), moment matching for high Pareto k; "
                          "stacking weights",
                "separation_rule": f"|Δelpd| > {SEPARATION_SE:g}·se(Δ) and |Δelpd| ≥ "
                                   f"{SEPARATION_MIN_ELPD:g}"},
        "engine": any_fit.engine,
        "ci_prob": result.ci_prob,
        "priors": {law: {k: str(v) for k, v in f.spec.priors.items()}
                   for law, f in result.fits.items()},
        "fixed": any_fit.spec.fixed,
        "constants": any_fit.spec.constants.as_dict(),
        "inputs": result.inputs,
        "timing": {k: round(v, 3) for k, v in result.timing.items()},
    }


def _fmt(x, spec=".1f"):
    return "—" if x is None or (isinstance(x, float) and not math.isfinite(x)) \
        else format(x, spec)


def format_report(result: GapResult) -> str:
    """The terminal report: model table, delta_b, κ, sensitivity, verdict, notes."""
    pct = f"{100 * result.ci_prob:g}%"
    lines = [f"janssen gap: {' + '.join(Path(p).name for p in result.inputs)}, engine "
             f"{result.fits['shared'].engine}, {result.timing['wall_s']:.0f} s", ""]
    head = (f"{'model':<12}{'elpd_loo':>10}{'se':>7}{'p_loo':>7}{'Δelpd':>8}{'dse':>6}"
            f"{'weight':>8}{'max k':>7}  diagnostics")
    lines += [head, "-" * len(head)]
    for law in sorted(GAP_LAWS, key=lambda m: -result.loo[m]["elpd_loo"]):
        i, d = result.loo[law], result.fits[law].diagnostics
        diag = "ok" if d["ok"] else (f"FAILED ({d['divergences']} div, R-hat "
                                      f"{_fmt(d['max_r_hat'], '.3f')}, ESS "
                                      f"{_fmt(d['min_ess_bulk'], '.0f')})")
        lines.append(f"{law:<12}{i['elpd_loo']:>10.1f}{i['se']:>7.1f}{i['p_loo']:>7.1f}"
                     f"{i['elpd_diff']:>8.1f}{i['dse']:>6.1f}{i['weight']:>8.2f}"
                     f"{i['max_pareto_k']:>7.2f}  {diag}")
    s = result
    lines += ["", f"{'':<28}{'mean':>9}{'sd':>9}{pct + ' low':>10}{pct + ' high':>10}"]
    for label, q in (("delta_b = b_slider − b_col", s.delta_b),
                     ("b_slider (mu_differs)", s.b_slider), ("b_col (mu_differs)", s.b_col),
                     ("kappa (K_moves)", s.kappa)):
        lines.append(f"{label:<28}{q['mean']:>9.4f}{q['sd']:>9.4f}{q['ci_low']:>10.4f}"
                     f"{q['ci_high']:>10.4f}")
    sens = s.sensitivity
    if sens["settings"]:
        lines += ["", "prior sensitivity (refits):",
                  f"  {'setting':<14}{'prior':<52}{'delta_b':>17}{'kappa':>17}  verdict",
                  f"  {'base':<14}{'':<52}{_summ(s.delta_b):>17}{_summ(s.kappa):>17}  "
                  f"{sens['base_verdict']}"]
        for key, v in sens["settings"].items():
            lines.append(f"  {key:<14}{v['prior']:<52}{_summ(v['delta_b']):>17}"
                         f"{_summ(v['kappa']):>17}  {v['verdict']}")
    lines += ["", "verdict:"] + textwrap.wrap(s.verdict, 92, initial_indent="  ",
                                              subsequent_indent="  ")
    if s.notes:
        lines.append("notes:")
        for note in s.notes:
            lines += textwrap.wrap(note, 92, initial_indent="  - ", subsequent_indent="    ")
    return "\n".join(lines)


def _comparison_frame(result):
    import pandas as pd

    rows = {law: {k: result.loo[law].get(k) for k in _MODEL_KEYS} for law in GAP_LAWS}
    return pd.DataFrame(rows).T.rename_axis("model")


def _sensitivity_frame(result):
    import pandas as pd

    rows = {"base": {"prior": "", "delta_b_mean": result.delta_b["mean"],
                     "delta_b_sd": result.delta_b["sd"], "kappa_mean": result.kappa["mean"],
                     "kappa_sd": result.kappa["sd"],
                     "verdict": result.sensitivity["base_verdict"]}}
    for key, v in result.sensitivity["settings"].items():
        rows[key] = {"prior": v["prior"], "delta_b_mean": v["delta_b"]["mean"],
                     "delta_b_sd": v["delta_b"]["sd"], "kappa_mean": v["kappa"]["mean"],
                     "kappa_sd": v["kappa"]["sd"], "verdict": v["verdict"]}
    return pd.DataFrame(rows).T.rename_axis("setting")


def write_gap_outputs(result: GapResult, out_dir) -> list:
    """Posteriors (netCDF, one per model), tables, JSON and figures, all or nothing.

    Returns the names of the files written.
    """
    import pandas as pd

    from .gap_figures import gap_figures
    from .output import atomic_directory

    with atomic_directory(out_dir) as tmp:
        for law, f in result.fits.items():
            f.tree.to_netcdf(tmp / f"posterior_{law}.nc")
            pd.DataFrame(f.summary).T.rename_axis("parameter").to_csv(tmp / f"summary_{law}.csv")
        _comparison_frame(result).to_csv(tmp / "comparison.csv")
        _sensitivity_frame(result).to_csv(tmp / "sensitivity.csv")
        (tmp / "gap.json").write_text(json.dumps(gap_json(result), indent=2) + "\n")
        gap_figures(result, tmp)
        names = sorted(p.name for p in tmp.iterdir())
    return names


# ---------------------------------------------------------------------------
# the command line
# ---------------------------------------------------------------------------


def _load_in_order(files):
    """Load ``COLUMN.csv SLIDER.csv [STATIC.csv ...]`` and check the order."""
    from .loading import load_datasets

    if len(files) < 2:
        raise UsageError("janssen gap needs COLUMN.csv SLIDER.csv [STATIC.csv ...]")
    datasets = load_datasets(files)
    first = datasets[0]
    if first.kind != "column":
        raise InputError(f"the first file must be a column file (steady force against "
                         f"velocity); this is a {first.kind} file", file=first.path)
    if not any(ds.kind == "slider" for ds in datasets[1:]):
        raise UsageError("janssen gap needs a slider file after the column file "
                         "(COLUMN.csv SLIDER.csv [STATIC.csv ...])")
    return datasets


def command_gap(args) -> int:
    """``janssen gap COLUMN.csv SLIDER.csv [STATIC.csv]``: report, JSON, outputs."""
    from .fitting import fit_options

    fixed, constants, priors = fit_options(args)
    datasets = _load_in_order(args.files)
    result = run_gap(datasets, engine=args.engine, draws=args.draws, tune=args.tune,
                     chains=args.chains, seed=args.seed, priors=priors, fixed=fixed,
                     constants=constants, ci_prob=args.ci_prob)
    if args.out:
        write_gap_outputs(result, args.out)
    if args.json:
        print(json.dumps(gap_json(result)))
    else:
        print(format_report(result))
        if args.out:
            print(f"outputs written to {args.out}")
    bad = {law: f.diagnostics for law, f in result.fits.items() if not f.diagnostics["ok"]}
    if args.strict and bad:
        raise DiagnosticsFailed("; ".join(f"{law}: divergences={d['divergences']}, "
                                          f"max_r_hat={d['max_r_hat']}, "
                                          f"min_ess_bulk={d['min_ess_bulk']}"
                                          for law, d in bad.items()))
    return 0
