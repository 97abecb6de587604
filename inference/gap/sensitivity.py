"""Prior sensitivity by refitting: the prior sd of K and of κ scaled by 3 and by 1/3.

The models holding the parameter are refitted and delta_b, κ, the
comparison and the verdict recomputed (:data:`DEFAULT_SENSITIVITY`).
arviz's power-scaling ``psense`` is not used: half of these models' prior is
a ``pm.Potential`` on the products K·µ, which ``pm.compute_log_prior`` does
not see.
"""

from janssen.models.priors import Prior, prior_for

from .compare import short_verdict
from .data import GAP_LAWS
from .fits import evaluate_laws, fit_laws

__all__ = ["DEFAULT_SENSITIVITY", "scaled_prior", "factor_text", "run_sensitivity"]


#: Prior sensitivity: (parameter, factor on its prior sd), each a set of refits.
DEFAULT_SENSITIVITY = (("K", 3.0), ("K", 1 / 3), ("kappa", 3.0), ("kappa", 1 / 3))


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


def factor_text(factor) -> str:
    inverse = 1 / factor
    if factor < 1 and abs(inverse - round(inverse)) < 1e-9:
        return f"1/{round(inverse)}"
    return f"{factor:g}"


def run_sensitivity(datasets, settings, base, held, kw, priors, fixed, loo_cache, ci_prob,
                 moment_match, reference):
    out, skipped = {}, []
    ref_db, ref_kappa, ref_label = reference
    for name, factor in settings:
        key = f"{name}_sd_x{factor_text(factor)}"
        laws = [law for law in GAP_LAWS if name in held[law]]
        if name in fixed or not laws:
            skipped.append(f"{key} (the models do not sample {name})")
            continue
        prior = scaled_prior(prior_for(name, priors), factor)
        if prior is None:
            skipped.append(f"{key} (prior {prior_for(name, priors)} has no spread to scale)")
            continue
        refits = fit_laws(datasets, laws, held, kw, {**priors, name: prior}, fixed)
        fits = {**base, **refits}
        infos, differences, (db, _, _, kappa), findings = evaluate_laws(fits, loo_cache, ci_prob,
                                                                    moment_match)
        out[key] = {
            "parameter": name, "factor": factor, "prior": str(prior), "refit": laws,
            "delta_b": db, "kappa": kappa,
            "shift_sd": {"delta_b": _shift(db, ref_db), "kappa": _shift(kappa, ref_kappa)},
            "models": {law: {k: infos[law][k] for k in ("elpd_loo", "se", "weight")}
                       for law in GAP_LAWS},
            "differences": differences, "findings": findings, "verdict": short_verdict(findings),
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
