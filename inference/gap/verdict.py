"""The verdict in words, and the notes on humidity, K and LOO reliability.

The verdict separates two questions: *is there a gap* (delta_b's interval
excludes 0 and the shared model loses the comparison), and *do the data say
whether K or µ causes it*; when K_moves and mu_differs are within the
separation rule of :mod:`.compare` it says "the data cannot separate these".
"""

from janssen.models.priors import k_prior_rule

from .compare import SEPARATION_MIN_ELPD, SEPARATION_SE
from .data import rh_values
from .sensitivity import factor_text

__all__ = ["mean_sd_text", "verdict_text", "wall_sentence", "humidity_note", "k_note",
           "loo_note", "sensitivity_sentence"]


def mean_sd_text(s) -> str:
    return f"{s['mean']:.4f} ± {s['sd']:.4f}"


def wall_sentence(wall, findings, ci_prob) -> str:
    """The one-wall-law answer in words: K(V), how it moves, the static-K check."""
    if not wall:
        return ""
    pct = f"{100 * ci_prob:g}%"
    m, d, ks, kl = wall["K_moves_by"], wall["difference"], wall["K_static"], wall["K_slowest"]
    source = ("tripod + static Janssen data" if ks["source"] == "data" else
              "its prior, the paper's static value (no static Janssen file)")
    first = (f"Under one wall law (the column's wall friction is the slider's, level and "
             f"slope, as on the paper's Fig. 3a) K(V) = p(V)/µ_slider(V) is identified: it "
             f"moves by {m['mean']:+.3f} per decade ({pct} interval {m['ci_low']:+.3f} to "
             f"{m['ci_high']:+.3f}) over the column's velocities, and at the slowest "
             f"({kl['velocity_um_s']:g} µm/s) K = {mean_sd_text(kl)} against the static "
             f"K = {mean_sd_text(ks)} from {source} (difference {mean_sd_text(d)}, z = "
             f"{wall['z']:+.1f}).")
    if not wall["static_K_consistent"]:
        second = ("The static-K check fails: the dynamic K at the slowest velocity does not "
                  "meet the static K, so the one-wall-law reading is refuted (taking K "
                  "continuous from rest to slow flow): the column's wall friction differs "
                  "from the slider's, at least in level.")
    elif findings.get("status") == "gap":
        second = ("The static-K check passes: a K that moves with V and meets the static K "
                  "at slow flow explains the gap; so would a column friction that differs "
                  "from the slider's in slope only and meets it at the slowest velocity. "
                  "Force data cannot split those (K·µ is one product); a measurement of K "
                  "in flow (a wall normal-stress sensor) would.")
    else:
        second = "The static-K check passes."
    return f"{first} {second}"


def verdict_text(result_parts, findings, sensitivity_sentence, *, rh_signal=False,
                 wall="") -> str:
    db, bs, bc, kap, diffs, ci = result_parts
    pct = f"{100 * ci:g}%"
    s, km = diffs["shared_vs_best"], diffs["K_moves_vs_mu_differs"]
    gap_numbers = (f"delta_b = b_slider − b_col = {mean_sd_text(db)} ({pct} interval "
                   f"{db['ci_low']:.4f} to {db['ci_high']:.4f}; b_slider = {mean_sd_text(bs)}, "
                   f"b_col = {mean_sd_text(bc)} with K constant)")
    shared_words = (f"the shared model's elpd is {s['elpd_diff']:+.1f} ± {s['se']:.1f} "
                    f"against {s['best']}")
    if findings["status"] == "gap":
        first = (f"There is a gap: {gap_numbers}, and the shared model loses the LOO "
                 f"comparison ({shared_words}).")
    elif findings["status"] == "no gap":
        first = (f"No gap: {gap_numbers}; the interval covers 0 and the shared model is not "
                 f"beaten ({shared_words}). The column strengthens like the slider, so "
                 "there is nothing for K(V) or a column-specific µ to explain.")
        return " ".join([first, wall, sensitivity_sentence]).strip()
    else:
        which = ("delta_b's interval excludes 0 but the shared model is not clearly beaten"
                 if findings["delta_b_excludes_0"] else
                 "the shared model loses but delta_b's interval covers 0")
        first = f"Inconclusive about the gap: {which} ({gap_numbers}; {shared_words})."
    km_words = (f"elpd(K_moves) − elpd(mu_differs) = {km['elpd_diff']:+.1f} ± "
                f"{km['se']:.1f}")
    kappa_words = (f"κ = {mean_sd_text(kap)} in K_moves, K(V) ∝ V^κ (free column level)")
    structure = ("the curvature of K(V)·µ(V) over the velocities measured"
                 + (" and the change of the column's velocity slope with RH" if rh_signal
                    else ""))
    if findings["separable"]:
        other = "mu_differs" if findings["favoured"] == "K_moves" else "K_moves"
        second = (f"K or µ, with a free column friction level: the data favour "
                  f"{findings['favoured']} over {other} "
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
        second = (f"K or µ, with a free column friction level: the data cannot "
                  f"separate these ({km_words}, {why}{lean}; "
                  f"{kappa_words}). K and µ enter the column force only as the product "
                  "K·µ, so a K that changes with V and a column friction with its own b "
                  "predict the column nearly alike; the split comes from the slider and "
                  f"static data, the priors and only weakly from {structure}.")
    return " ".join([first, second, wall, sensitivity_sentence]).strip()


def humidity_note(groups) -> str:
    col = rh_values(groups["column"])
    sld = rh_values(groups["slider"])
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


def k_note(groups, fits) -> str:
    k = fits["mu_differs"].summary.get("K")
    prior = fits["mu_differs"].spec.priors.get("K")
    if k is None:
        return "K is fixed (--set K=...)."
    kinds = sorted({ds.kind for ds in groups["static"]})
    rule = k_prior_rule(kinds) + "."
    kd = fits["K_moves"].spec.priors.get("K_dyn")
    dyn = (f" In K_moves the flowing column's K(V) = K_dyn·(V/V_anchor)^κ is a "
           f"quantity of its own (K_dyn {kd}, at the geometric mean of the column's "
           "velocities), not tied to the static K: whether they meet at slow flow is the "
           "one-wall-law check." if kd is not None else "")
    if "static_janssen" not in kinds:
        return (f"{rule} No static Janssen file: the static K rests on its prior ({prior}); "
                f"the column measures only K·µ (K = {mean_sd_text(k)} in mu_differs).{dyn}")
    return (f"{rule} K is informed by the {' and '.join(kinds)} data: K = {mean_sd_text(k)} "
            f"in mu_differs.{dyn}")


def loo_note(loo) -> str | None:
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
    flat = [f"{law} ({info['degenerate_tails']} rows)" for law, info in loo.items()
            if info.get("degenerate_tails")]
    if flat:
        notes.append("LOO: no Pareto tail could be fitted (the largest importance ratios are "
                     "all equal, usually draws repeated by a stuck chain) in "
                     + "; ".join(flat) + "; those rows use raw importance weights and count "
                     "as unreliable (k = inf).")
    return " ".join(notes) or None


def sensitivity_sentence(sens) -> str:
    if not sens["settings"]:
        return ""
    names = ", ".join(f"{v['parameter']} prior sd ×{factor_text(v['factor'])}"
                      if v.get("kind", "prior width") == "prior width"
                      else f"K(V)'s prior at the {k.removeprefix('anchor_')} velocity"
                      for k, v in sens["settings"].items())
    shift_db = max(abs(v["shift_sd"]["delta_b"]) for v in sens["settings"].values())
    shift_k = max(abs(v["shift_sd"]["kappa"]) for v in sens["settings"].values())
    moves = (f"delta_b moves by at most {shift_db:.2g} and κ by at most {shift_k:.2g} of "
             "their posterior sds")
    shift_km = max(abs(v["shift_sd"].get("K_moves_vs_mu_differs_se", 0.0))
                   for v in sens["settings"].values())
    moves += (f", elpd(K_moves) − elpd(mu_differs) by at most {shift_km:.2g} of its "
              "standard error")
    if sens["stable"]:
        return f"Sensitivity: the verdict is the same under {names}; {moves}."
    changes = "; ".join(
        f"{k}: {sens['settings'][k]['verdict']}"
        + ("" if sens["settings"][k]["loo_reliable"] else
           f", with unreliable LOO (Pareto k up to {sens['settings'][k]['max_pareto_k']:.2f})")
        for k in sens["changed"])
    return (f"Sensitivity: the verdict changes ({changes}); {moves}. "
            "Read the verdict as resting on those choices there.")
