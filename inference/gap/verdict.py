"""The verdict in words, and the notes on humidity, K and LOO reliability.

The verdict separates two questions: *is there a gap* (delta_b's interval
excludes 0 and the shared model loses the comparison), and *do the data say
whether K or µ causes it*; when K_moves and mu_differs are within the
separation rule of :mod:`.compare` it says "the data cannot separate these".
A gap is read with K constant, the flowing column's K being the static K
(:func:`gap_assumption`): with a static Janssen file that is the measured K,
without one the paper's static value through K's prior, which then decides
whether there is a gap. A failed static-K check refutes one wall law *with*
K continuous from rest to the slowest flow, and leaves K or µ undecided.
"""

from janssen.models.priors import k_prior_rule

from .compare import SEPARATION_MIN_ELPD, SEPARATION_SE
from .data import rh_values
from .sensitivity import PRIOR_DRIVEN_RATIO, factor_text

__all__ = ["mean_sd_text", "verdict_text", "wall_sentence", "gap_assumption",
           "gap_assumption_sentence", "humidity_note", "rh_mismatch_note", "k_note",
           "loo_note", "sensitivity_sentence"]


def mean_sd_text(s) -> str:
    return f"{s['mean']:.4f} ± {s['sd']:.4f}"


def wall_sentence(wall, findings, ci_prob) -> str:
    """The one-wall-law answer in words: K(V), how it moves, the static-K check
    (``findings["k_in_flow"]``: wall-stress data measured K in flow)."""
    if not wall:
        return ""
    measured = findings.get("k_in_flow") and findings.get("favoured")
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
        v = kl["velocity_um_s"]
        second = (f"The static-K check fails: the dynamic K at {v:g} µm/s does not meet the "
                  f"static K. Refuted: one wall law with K continuous from rest to the "
                  f"slowest flow ({v:g} µm/s).")
        second += (f" Of the readings left (a column friction level of its own, a K that "
                   f"moves and meets the static K below {v:g} µm/s, a constant flowing K "
                   f"different from the static K), which the column forces cannot tell "
                   f"apart, the wall stresses decide: {findings['favoured']} (above)."
                   if measured else
                   f" Not decided, K or µ: a column wall friction level of its own, a K that "
                   f"moves and meets the static K below {v:g} µm/s, and a constant flowing K "
                   "different from the static K give the same column forces; force data "
                   "cannot separate them, a measurement of K in flow (a wall normal-stress "
                   "sensor) would.")
    elif findings.get("status") == "gap" and measured:
        second = (f"The static-K check passes; of a K that moves with V and meets the static "
                  f"K at slow flow and a column friction that differs from the slider's in "
                  f"slope only, the wall stresses decide: {findings['favoured']} (above).")
    elif findings.get("status") == "gap":
        second = ("The static-K check passes: a K that moves with V and meets the static K "
                  "at slow flow explains the gap; so would a column friction that differs "
                  "from the slider's in slope only and meets it at the slowest velocity. "
                  "Force data cannot split those (K·µ is one product); a measurement of K "
                  "in flow (a wall normal-stress sensor) would.")
    else:
        second = "The static-K check passes."
    return f"{first} {second}"


def gap_assumption(fits, slopes, static_from_data) -> dict:
    """What "is there a gap" assumes about K, for ``findings["gap_assumes"]``.

    delta_b and the shared model's loss are read with K constant: the
    flowing column's K is the static K, measured (static Janssen file) or
    the paper's through K's prior. ``K_for_shared`` is the constant K with
    which the shared law (the slider's b) would give the column's slope,
    K·b_col/b_slider (posterior means of ``mu_differs``).
    """
    bs, bc = slopes
    k = fits["mu_differs"].summary.get("K")
    prior = fits["shared"].spec.priors.get("K")
    fixed = getattr(fits["shared"].spec, "fixed", {}).get("K")
    k_mean = k["mean"] if k is not None else fixed
    k_for_shared = (k_mean * bc["mean"] / bs["mean"]
                    if k_mean is not None and bs["mean"] else None)
    return {"flowing_K": "the static K",
            "static_K_source": ("fixed" if fixed is not None else
                                "data" if static_from_data else "prior"),
            "K_prior": (f"K fixed at {fixed:g}" if fixed is not None else
                        None if prior is None else str(prior)),
            "K_for_shared": k_for_shared}


def gap_assumption_sentence(assumes) -> str:
    """The gap's assumption about K in words (see :func:`gap_assumption`)."""
    if assumes is None or assumes["K_prior"] is None:
        return ""
    alt = (f"; a flowing K near {assumes['K_for_shared']:.2f} would let the shared law fit "
           "the column's slope" if assumes["K_for_shared"] else "")
    if assumes["static_K_source"] == "fixed":
        return (f"This reading assumes that the flowing column's K is the static K, here "
                f"{assumes['K_prior']} (--set){alt}.")
    if assumes["static_K_source"] == "data":
        return (f"This reading assumes that the flowing column's K is the static K measured "
                f"by the static Janssen data (K prior {assumes['K_prior']}){alt}.")
    return (f"This reading assumes that the flowing column's K equals the paper's static "
            f"K, given by K's prior {assumes['K_prior']} (no static Janssen file): that "
            f"prior decides whether there is a gap{alt}.")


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
    assumes = gap_assumption_sentence(findings.get("gap_assumes"))
    if findings["status"] == "gap":
        first = (f"There is a gap: {gap_numbers}, and the shared model loses the LOO "
                 f"comparison ({shared_words}). {assumes}").strip()
    elif findings["status"] == "no gap":
        first = (f"No gap: {gap_numbers}; the interval covers 0 and the shared model is not "
                 f"beaten ({shared_words}). The column strengthens like the slider, so "
                 "there is nothing for K(V) or a column-specific µ to explain.")
        return " ".join([first, wall, sensitivity_sentence]).strip()
    else:
        which = ("delta_b's interval excludes 0 but the shared model is not clearly beaten"
                 if findings["delta_b_excludes_0"] else
                 "the shared model loses but delta_b's interval covers 0")
        first = (f"Inconclusive about the gap: {which} ({gap_numbers}; {shared_words}). "
                 f"{assumes}").strip()
    km_words = (f"elpd(K_moves) − elpd(mu_differs) = {km['elpd_diff']:+.1f} ± "
                f"{km['se']:.1f}")
    kappa_words = (f"κ = {mean_sd_text(kap)} in K_moves, K(V) ∝ V^κ (free column level)")
    structure = ("the curvature of K(V)·µ(V) over the velocities measured"
                 + (" and the change of the column's velocity slope with RH" if rh_signal
                    else ""))
    if findings["separable"] and findings.get("k_in_flow"):
        other = "mu_differs" if findings["favoured"] == "K_moves" else "K_moves"
        second = (f"K or µ: the data favour {findings['favoured']} over {other} ({km_words}, "
                  f"more than {SEPARATION_SE:g} standard errors of the difference; "
                  f"{kappa_words}). The wall stresses read the flowing K (σ_rr = K·σ_zz) "
                  "apart from K·µ: a K that moves with V and a constant K with a column "
                  "friction of its own predict them differently, so this rests on a "
                  "measurement, not on the shape of K·µ; it holds as far as the Janssen "
                  "profile of the wall stress does.")
    elif findings["separable"]:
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


def rh_mismatch_note(wall) -> str | None:
    """A line when K(V) = p/µ_slider compares column and slider across an RH difference
    that no humidity slope carries (:func:`.wall.evaluation_rh`)."""
    d = (wall or {}).get("rh_mismatch_pct")
    if not d:
        return None
    return (f"One wall law: the column and the slider were each measured at one RH, "
            f"{abs(d):g} % RH apart (column − slider = {d:+g} %), and no file informs a "
            f"humidity slope, so K(V) = p/µ_slider and the static-K check compare them "
            f"across that difference; at the bundled data's c_rh (0.00266 per % RH) it "
            f"would be about {wall['rh_mismatch_in_K_pct']:.1f} % in K(V). A file over "
            "several RH (column or slider) would carry one to the other.")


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
    if groups.get("wall_stress"):
        dyn += (" A wall-stress file reads the flowing K (σ_rr = K·σ_zz): K in shared and "
                "mu_differs, K(V) in K_moves, on the column's own law.")
    if "static_janssen" not in kinds:
        measures = ("the column's forces measure only K·µ, the wall stresses K"
                    if groups.get("wall_stress") else "the column measures only K·µ")
        return (f"{rule} No static Janssen file: the static K rests on its prior ({prior}); "
                f"{measures} (K = {mean_sd_text(k)} in mu_differs).{dyn}")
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
    """The sensitivity report in words: the prior and anchor settings (mean shifts and the
    verdict), which widths are the priors', and the static tie moved."""
    parts = [p for p in (_settings_words(sens), _width_words(sens.get("prior_dependence")),
                         _tie_words(sens)) if p]
    return " ".join(parts)


def _settings_words(sens) -> str:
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


_QUANTITY_WORDS = {"delta_b": "delta_b", "kappa": "κ",
                   "K_moves_vs_mu_differs": "elpd(K_moves) − elpd(mu_differs)"}


def _width_words(dependence) -> str:
    """Which posterior widths follow a prior's width (see :func:`.sensitivity.width_dependence`)."""
    if not dependence or not any(d["sd_ratio"] for d in dependence.values()):
        return ""
    driven, steady = [], []
    for q, d in dependence.items():
        if not d["sd_ratio"]:
            continue
        ratios = ", ".join(f"×{r:.2f} under {k}" for k, r in d["sd_ratio"].items())
        own = (f"; posterior sd / prior sd {d['posterior_over_prior_sd']:.2f}"
               if "posterior_over_prior_sd" in d else "")
        (driven if d["prior_driven"] else steady).append(
            f"{_QUANTITY_WORDS[q]}'s sd {ratios}{own}")
    words = []
    if driven:
        words.append("Prior-driven widths (a posterior sd that moves by more than "
                     f"×{PRIOR_DRIVEN_RATIO:g} with a prior's width is the prior's, not the "
                     "data's): " + "; ".join(driven) + ".")
    if steady:
        words.append(f"Widths set by the data (within ×{PRIOR_DRIVEN_RATIO:g}): "
                     + "; ".join(steady) + ".")
    return " ".join(words)


def _tie_words(sens) -> str:
    """The static-K check with the tie moved below the slowest column velocity."""
    rows = sens.get("static_tie") or []
    if not rows:
        return ""
    said = []
    for r in rows:
        v = f"{r['velocity_um_s']:g} µm/s ({r['decades_below_slowest']:g} decade(s) lower)"
        if not r["evaluated"]:
            said.append(f"at {v} not evaluated ({r['why']})")
            continue
        check = "passes" if r["static_K_consistent"] else "fails"
        said.append(f"at {v} the check {check} (z {r['z']:+.1f}; verdict: {r['verdict']})")
    head = ("Static tie moved (K(V) = p/µ_slider tied to the static K below the slowest "
            "column velocity, extrapolated by the fitted laws): ")
    tail = (" The verdict depends on where the dynamic and static K are tied, which force "
            "data do not fix." if sens.get("tie_changes_verdict") else "")
    return head + "; ".join(said) + "." + tail
