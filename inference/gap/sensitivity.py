"""Sensitivity to prior widths and the K(V) anchor, by reweighting; the level assumption.

- prior widths: the prior sd of K (with K_dyn) and of κ multiplied by 3 and
  by 1/3 (:data:`DEFAULT_SENSITIVITY`), in the models holding the parameter;
- anchors: K_moves's prior of K(V) placed at the column's slowest and at its
  fastest velocity instead of their geometric mean (:data:`DEFAULT_ANCHORS`):
  the verdict must not move with it;
- the level assumption is reported beside them: the LOO comparison gives the
  column a friction level of its own, the one-wall-law reading
  (:mod:`.wall`) ties it to the slider's; both are in the findings;
- the static tie: the one-wall-law check ties the dynamic K to the static K
  at the slowest column velocity; :func:`tie_sensitivity` moves that tie
  1 and 2 decades below it (:data:`DEFAULT_TIES`, K(V) extrapolated by the
  fitted laws, no refit) and says whether the check and the verdict change.

Each setting records the shift of every reported quantity's mean (in base
posterior sds, ``shift_sd``) and the ratio of its posterior sd to the
base's (``sd_ratio``). A width that follows a prior's width is the prior's,
not the data's: :func:`width_dependence` marks a quantity ``prior_driven``
when a prior-width setting changes its posterior sd by more than
:data:`PRIOR_DRIVEN_RATIO` either way, and gives posterior sd / prior sd for
a quantity with a prior of its own (κ). Under K_moves the column fixes only
the product and its log-slope at the anchor, so κ's width is K_dyn's prior's
(its sd 0.014, 0.027, 0.040 for a K_dyn prior sd of 0.17, 0.5, 1.5).

A setting changes a prior only, so each law it touches is first evaluated by
Pareto-smoothed importance reweighting of its base draws (:mod:`.reweight`;
no sampling). Where PSIS's k̂ of those weights, or of a LOO row under them,
is above ``good_k``, the law is refitted instead: a refit samples the model
compiled once (:mod:`.compiled`), whose prior widths and anchor are shared
variables of its graph. Each setting records which laws were ``reweighted``
and which ``refit``, with the weights' k̂. ``run_sensitivity(...,
reweight=False)`` refits every law (the earlier method, for comparison).
arviz's power-scaling ``psense`` is not used: half of these models' prior is
a ``pm.Potential`` on the products K·µ, which ``pm.compute_log_prior`` does
not see; the weights here are those Potentials' own terms.
"""

import math

from janssen.models.priors import Prior, prior_for
from scipy.stats import truncnorm

from .compare import overall_label, short_verdict
from .compiled import prior_scaling_terms
from .data import GAP_LAWS
from .fits import evaluate_laws, fit_laws
from .invariance import anchor_log_weights
from .loo import relative_efficiency
from .reweight import good_k, reweighted_fit, reweighted_loo, smoothed_log_weights
from .wall import static_tie

__all__ = ["DEFAULT_SENSITIVITY", "DEFAULT_ANCHORS", "DEFAULT_TIES", "PRIOR_DRIVEN_RATIO",
           "QUANTITIES", "POSTERIOR_QUANTITIES", "scaled_prior", "factor_text", "prior_sd",
           "run_sensitivity", "width_dependence", "tie_sensitivity"]


#: Prior sensitivity: (parameter, factor on its prior sd), each a set of refits.
DEFAULT_SENSITIVITY = (("K", 3.0), ("K", 1 / 3), ("kappa", 3.0), ("kappa", 1 / 3))

#: Where K_moves's prior on K(V) may sit instead of the geometric mean of the
#: column's velocities (each a K_moves refit).
DEFAULT_ANCHORS = ("slowest", "fastest")

#: Where else the static-K check may tie the dynamic K to the static one: decades below
#: the slowest column velocity (the base check ties them there).
DEFAULT_TIES = (1.0, 2.0)

#: A quantity is prior-driven when a prior-width setting multiplies its posterior sd by
#: more than this, or divides it by more than this (a ×3 wider prior: a data-driven width
#: moves by a few %, κ's under K_moves by ×1.5).
PRIOR_DRIVEN_RATIO = 1.25

#: The reported quantities of every setting (``shift_sd`` and ``sd_ratio``; the elpd
#: difference's width is its standard error).
QUANTITIES = ("delta_b", "kappa", "K_moves_vs_mu_differs")

#: The posterior quantities whose width can be the prior's (:func:`width_dependence`).
POSTERIOR_QUANTITIES = ("delta_b", "kappa")

#: The prior-width names a setting scales: K's setting scales K_dyn's too.
_SCALED_WITH = {"K": ("K", "K_dyn"), "kappa": ("kappa",)}


def scaled_prior(prior, factor):
    """``prior`` with its spread multiplied by ``factor`` (location kept).

    Scales ``sigma`` (Normal, StudentT, TruncatedNormal, HalfNormal,
    LogNormal), ``beta`` (HalfCauchy) or the width of a Uniform about its
    centre (a lower bound at or above 0 stays so). Returns None for a family
    without a spread parameter (Gamma, Exponential), which the sensitivity
    analysis then skips.
    """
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


def prior_sd(prior) -> float:
    """The standard deviation of a prior (a TruncatedNormal's after truncation)."""
    a = prior.args
    if prior.dist == "TruncatedNormal":
        lo = (a.get("lower", -math.inf) - a["mu"]) / a["sigma"]
        hi = (a.get("upper", math.inf) - a["mu"]) / a["sigma"]
        return float(truncnorm(lo, hi, loc=a["mu"], scale=a["sigma"]).std())
    if prior.dist in ("Normal", "HalfNormal"):
        return a["sigma"] * (1.0 if prior.dist == "Normal" else math.sqrt(1 - 2 / math.pi))
    return prior.scale()


def factor_text(factor) -> str:
    inverse = 1 / factor
    if factor < 1 and abs(inverse - round(inverse)) < 1e-9:
        return f"1/{round(inverse)}"
    return f"{factor:g}"


def _used_prior(compiled, name, priors):
    """The prior a compiled model used for ``name`` (the K-prior rule applied)."""
    for cl in compiled.values():
        if name in cl.spec.priors:
            return cl.spec.priors[name]
    return prior_for(name, priors)


def _entry(fits, changed, loo_cache, ci_prob, moment_match, reference, static_from_data,
           compiled):
    """One setting's results; ``changed`` is ``{law: (how, fit, weights k̂ or None, why)}``
    for the laws the setting touches, ``how`` "reweighted" or "refit" (``why`` the
    reason for a refit, else None)."""
    ref_db, ref_kappa, _, ref_km = reference
    infos, differences, (db, _, _, kappa), findings = evaluate_laws(
        fits, loo_cache, ci_prob, moment_match, static_from_data=static_from_data,
        compiled=compiled)
    km = differences["K_moves_vs_mu_differs"]
    # The elpd difference's width is its standard error.
    new = {"delta_b": db, "kappa": kappa, "K_moves_vs_mu_differs": {"sd": km["se"]}}
    ref = {"delta_b": ref_db, "kappa": ref_kappa,
           "K_moves_vs_mu_differs": {"sd": ref_km["se"]}}
    return {
        "refit": sorted(law for law, c in changed.items() if c[0] == "refit"),
        "reweighted": sorted(law for law, c in changed.items() if c[0] == "reweighted"),
        "weights_k_hat": {law: c[2] for law, c in changed.items() if c[2] is not None},
        "refit_why": {law: c[3] for law, c in changed.items() if c[0] == "refit"},
        "delta_b": db, "kappa": kappa,
        "shift_sd": {"delta_b": _shift(db, ref_db), "kappa": _shift(kappa, ref_kappa),
                     "K_moves_vs_mu_differs_se": ((km["elpd_diff"] - ref_km["elpd_diff"])
                                                  / ref_km["se"] if ref_km["se"] else 0.0)},
        # The width beside the mean: a posterior sd that follows the prior's is the prior's.
        "sd_ratio": {q: _ratio(new[q], ref[q]) for q in QUANTITIES},
        "models": {law: {k: infos[law][k] for k in ("elpd_loo", "se", "weight")}
                   for law in GAP_LAWS},
        "differences": differences, "findings": findings, "verdict": short_verdict(findings),
        # A reweighted law's draws are its base fit's: the base diagnostics apply.
        "diagnostics_ok": all(c[1].diagnostics["ok"] for c in changed.values()),
        "max_pareto_k": max(infos[law]["max_pareto_k"] for law in GAP_LAWS),
        "loo_reliable": not any(infos[law]["n_high_k"] for law in GAP_LAWS),
    }


def _reweighted(base, base_elpd, log_w, *, seed, settings):
    """``(fit, elpd, info, k̂, why)`` of ``base`` reweighted by raw log weights ``log_w``,
    or ``(None, None, None, k̂, why)`` where PSIS says the weights, or a LOO row under them
    that the base's LOO did not need to correct, are unreliable (:mod:`.reweight`: the
    caller refits; ``why`` says which)."""
    lw, k_hat = smoothed_log_weights(log_w, r_eff=relative_efficiency(base.tree))
    limit = good_k(lw.size)
    if k_hat > limit:
        return None, None, None, k_hat, f"the weights' k̂ {k_hat:.2f} > {limit:.2f}"
    elpd, info = reweighted_loo(base, log_w, base=base_elpd)
    if info["new_high_k"]:
        return None, None, None, k_hat, (f"{info['new_high_k']} LOO row(s) with k̂ > "
                                         f"{limit:.2f} under the weights")
    return reweighted_fit(base, lw, seed=seed, settings=settings), elpd, info, k_hat, None


def _log_weights(compiled, base, law, *, prior_scales=None, anchor_decades=None):
    """Raw log importance weights that take ``base[law]``'s draws to the setting's prior."""
    if anchor_decades is not None:
        return anchor_log_weights(base[law], anchor_decades)
    return prior_scaling_terms(compiled[law], base[law].tree["posterior"], prior_scales)


def _setting(compiled, base, laws, kw, loo_cache, *, reweight, prior_scales=None,
             anchor_decades=None):
    """Reweight each of ``laws`` where PSIS allows (all refitted without ``reweight``),
    refit the others; the fits, what was done to each law, and the LOO cache to evaluate
    them with."""
    fits, changed, cache = dict(base), {}, dict(loo_cache)
    setting = dict(prior_scales=prior_scales, anchor_decades=anchor_decades)
    recorded = ({"k_anchor_decades": anchor_decades} if anchor_decades is not None
                else {"prior_scales": prior_scales})
    to_refit = []
    for i, law in enumerate(laws):
        fit = k_hat = None
        why = "reweighting off"
        if reweight:
            _, base_elpd, base_info = loo_cache[law]
            fit, elpd, info, k_hat, why = _reweighted(
                # only a base LOO that moment-matched rows has a correction to carry
                base[law], base_elpd if base_info["moment_matched"] else None,
                _log_weights(compiled, base, law, **setting),
                seed=kw["seed"] + 7919 * (i + 1), settings=recorded)
        if fit is None:
            to_refit.append(law)
            changed[law] = ("refit", None, k_hat, why)
            continue
        fits[law], cache[law] = fit, (fit, elpd, info)
        changed[law] = ("reweighted", base[law], k_hat, None)
    if to_refit:
        refits = fit_laws(compiled, to_refit, kw, **setting)
        fits.update(refits)
        changed.update({law: ("refit", refits[law], *changed[law][2:]) for law in to_refit})
    return fits, changed, cache


def run_sensitivity(compiled, settings, anchors, base, held, kw, priors, fixed, loo_cache,
                    ci_prob, moment_match, reference, *, static_from_data=True,
                    reweight=True):
    """Each setting by reweighting the base draws (a refit where PSIS's k̂ says the
    reweighting is unreliable, or for every law with ``reweight=False``); what changed.

    ``reference`` is ``(delta_b, kappa, verdict label, K_moves − mu_differs
    difference)`` of the base fits.
    """
    out, skipped = {}, []
    for name, factor in settings:
        key = f"{name}_sd_x{factor_text(factor)}"
        names = [n for n in _SCALED_WITH.get(name, (name,))
                 if any(n in compiled[law].scales for law in GAP_LAWS)]
        laws = [law for law in GAP_LAWS if any(n in compiled[law].scales for n in names)]
        if name in fixed or not laws:
            skipped.append(f"{key} (the models do not sample {name} with a prior width "
                           "to scale)")
            continue
        fits, changed, cache = _setting(compiled, base, laws, kw, loo_cache, reweight=reweight,
                                        prior_scales={n: factor for n in names})
        prior = "; ".join(f"{n}: {scaled_prior(_used_prior(compiled, n, priors), factor)}"
                          for n in names)
        out[key] = {"kind": "prior width", "parameter": name, "factor": factor,
                    "prior": prior,
                    **_entry(fits, changed, cache, ci_prob, moment_match, reference,
                             static_from_data, compiled)}
    km = compiled.get("K_moves")
    for where in anchors:
        if km is None or km.anchor is None:
            skipped.append(f"anchor_{where} (K_moves holds no K(V) anchor)")
            continue
        frame = km.spec.observed["obs_column"]["velocity_um_s"]
        v = float(frame.min() if where == "slowest" else frame.max())
        a = math.log10(v / km.spec.constants.v_ref_um_s)
        fits, changed, cache = _setting(compiled, base, ["K_moves"], kw, loo_cache,
                                        reweight=reweight, anchor_decades=a)
        out[f"anchor_{where}"] = {"kind": "anchor", "parameter": "K_dyn",
                                  "prior": f"K_dyn = K({v:g} µm/s), the {where} velocity",
                                  "anchor_velocity_um_s": v,
                                  **_entry(fits, changed, cache, ci_prob, moment_match,
                                           reference, static_from_data, compiled)}
    ref_label = reference[2]
    changed = [k for k, v in out.items() if v["verdict"] != ref_label]
    return {"method": "the base draws reweighted to each setting's prior (Pareto-smoothed "
                      "importance weights; a refit of the compiled model where k̂ > good_k): "
                      "prior widths scaled (models holding the parameter), K_moves's K(V) "
                      "anchor moved",
            "base_verdict": ref_label, "settings": out, "changed": changed,
            "stable": not changed, "skipped": skipped}


def width_dependence(settings, own_priors, base) -> dict:
    """Which reported quantities have a prior-driven width.

    Parameters
    ----------
    settings : dict
        ``run_sensitivity(...)["settings"]``.
    own_priors : dict
        ``{quantity: Prior}`` of the quantities with a prior of their own (κ).
    base : dict
        ``{quantity: summary}`` of the base fits (``sd``).

    Returns
    -------
    dict
        Per quantity of :data:`POSTERIOR_QUANTITIES`: ``sd_ratio`` (``{setting: ratio}``
        under the prior-width settings), ``prior_driven`` (a ratio beyond
        :data:`PRIOR_DRIVEN_RATIO` either way), ``by`` (those settings), and
        ``posterior_over_prior_sd`` where the quantity has a prior.
    """
    out = {}
    for q in POSTERIOR_QUANTITIES:
        ratios = {k: v["sd_ratio"][q] for k, v in settings.items()
                  if v.get("kind") == "prior width" and v["sd_ratio"].get(q) is not None}
        by = sorted(k for k, r in ratios.items()
                    if r > PRIOR_DRIVEN_RATIO or r < 1 / PRIOR_DRIVEN_RATIO)
        out[q] = {"sd_ratio": ratios, "prior_driven": bool(by), "by": by}
        if q in own_priors and base.get(q, {}).get("sd"):
            out[q]["posterior_over_prior_sd"] = base[q]["sd"] / prior_sd(own_priors[q])
            out[q]["prior"] = str(own_priors[q])
    return out


def tie_sensitivity(fit, findings, ties, ci_prob) -> dict:
    """The static-K check and the verdict with the tie moved ``ties`` decades below the
    slowest column velocity (``fit``: the ``mu_differs`` fit; no refit).

    Returns ``{"static_tie": [entry, ...], "tie_changes_verdict": bool}``, each entry
    :func:`.wall.static_tie`'s with ``decades_below_slowest`` and, where evaluated, the
    short ``verdict`` with that check.
    """
    wall = findings.get("one_wall_law")
    if wall is None or not ties:
        return {"static_tie": [], "tie_changes_verdict": False}
    v0, base = wall["tie_velocity_um_s"], short_verdict(findings)
    rows = []
    for decades in ties:
        entry = {"decades_below_slowest": float(decades),
                 **static_tie(fit, velocity_um_s=v0 * 10.0 ** -decades, ci_prob=ci_prob)}
        if entry["evaluated"]:
            moved = {**findings, "one_wall_law": {
                **wall, "static_K_consistent": entry["static_K_consistent"]}}
            entry["verdict"] = short_verdict({**moved, "overall": overall_label(moved)})
        rows.append(entry)
    return {"static_tie": rows,
            "tie_changes_verdict": any(r.get("verdict", base) != base for r in rows)}


def _ratio(new, ref):
    """Posterior sd under a setting over the base's (None where the base sd is 0)."""
    return new["sd"] / ref["sd"] if ref["sd"] else None


def _shift(new, ref) -> float:
    """Change of a posterior mean in units of the reference posterior sd (0 if fixed)."""
    return (new["mean"] - ref["mean"]) / ref["sd"] if ref["sd"] else 0.0
