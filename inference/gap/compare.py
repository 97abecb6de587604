"""The decision rule: elpd differences, when two models are told apart, the findings.

Two models are told apart when their elpd differs by more than
:data:`SEPARATION_SE` standard errors *of the difference* (pointwise, as
:func:`arviz.compare` computes ``dse``) and by at least
:data:`SEPARATION_MIN_ELPD` (below which arviz itself flags the difference as
unreliable). Stacking weights come from :func:`arviz.compare` (Yao et al.
2018).
"""

import math

import arviz as az
import numpy as np

__all__ = ["SEPARATION_SE", "SEPARATION_MIN_ELPD", "VERDICT_LABELS", "REFUTED",
           "elpd_difference", "distinct", "compare_models", "decide", "tested_hypothesis",
           "overall_label", "short_verdict"]


#: Two elpds differ when |Δelpd| exceeds this many standard errors of Δ ...
SEPARATION_SE = 2.0


#: ... and is at least this large (arviz flags |Δelpd| < 4 as "similar predictions").
SEPARATION_MIN_ELPD = 4.0


#: The label of a gap whose static-K check fails. The check refutes only the conjunction
#: "one wall law *and* a K continuous from rest to the slowest column velocity": a column
#: friction level of its own, a K that moves and meets the static K below that velocity,
#: and a constant flowing K ≠ static K give the same column forces, so it names no cause.
REFUTED = "one wall law refuted"


#: The one-line answers the verdict can give (the confusion matrix's columns).
VERDICT_LABELS = ("no gap", "inconclusive", "cannot separate", "K_moves", "mu_differs",
                  REFUTED)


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


def compare_models(elpds, infos):
    """Stacking weights and differences against the best model, into ``infos``."""
    table = az.compare(elpds, method="stacking", round_to="none")
    for law in elpds:
        infos[law].update(weight=float(table.loc[law, "weight"]),
                          elpd_diff=float(table.loc[law, "elpd_diff"]),
                          dse=float(table.loc[law, "dse"]))
    best = max(("K_moves", "mu_differs"), key=lambda law: infos[law]["elpd_loo"])
    return {"shared_vs_best": {**elpd_difference(elpds["shared"], elpds[best]),
                               "best": best},
            "K_moves_vs_mu_differs": elpd_difference(elpds["K_moves"], elpds["mu_differs"])}


def decide(delta_b: dict, differences: dict, one_wall_law: dict | None = None, *,
           k_in_flow: bool = False) -> dict:
    """The decisions behind the verdict.

    Parameters
    ----------
    delta_b : dict
        Summary of b_slider − b_col (``ci_low``, ``ci_high``).
    differences : dict
        As :attr:`GapResult.differences`.
    one_wall_law : dict, optional
        The summary of :func:`.wall.one_wall_law`.
    k_in_flow : bool
        Wall-stress data are among the inputs: they measure the flowing K, so the
        free-level comparison rests on a measurement and, where it separates, decides
        K or µ even where the static-K check fails (:func:`overall_label`).

    Returns
    -------
    dict
        ``delta_b_excludes_0``; ``shared_loses`` (the shared model's elpd is
        distinctly below the better of the other two); ``status``: ``gap``
        (both), ``no gap`` (neither) or ``inconclusive``; ``separable``
        (K_moves and mu_differs distinct by LOO, free column level);
        ``favoured``: the better of the two when separable, else None;
        ``one_wall_law``: ``{"K_moves_by", "moves", "static_K_consistent",
        "z", "K_slowest", "K_static", "tie_velocity_um_s", "tested", "refuted",
        "rh_mismatch_pct"}`` (``tested``: the hypothesis the static-K check
        tests, :func:`tested_hypothesis`; ``refuted``: the check failed);
        ``k_in_flow``: as given; ``k_or_mu``: what the free-level comparison says
        about the cause
        (``cannot separate`` or the favoured law); ``refuted``: the
        hypothesis the data refute (None when none is); ``undecided``: what
        stays open, in words (None when there is no gap); ``overall``: one
        of :data:`VERDICT_LABELS` (:func:`overall_label`).
    """
    excludes = delta_b["ci_low"] > 0 or delta_b["ci_high"] < 0
    s = differences["shared_vs_best"]
    loses = s["elpd_diff"] < 0 and distinct(s)
    status = "gap" if excludes and loses else "no gap" if not (excludes or loses) \
        else "inconclusive"
    km = differences["K_moves_vs_mu_differs"]
    separable = distinct(km)
    favoured = ("K_moves" if km["elpd_diff"] > 0 else "mu_differs") if separable else None
    out = {"delta_b_excludes_0": bool(excludes), "shared_loses": bool(loses),
           "status": status, "separable": bool(separable), "favoured": favoured,
           "k_or_mu": favoured or "cannot separate", "refuted": None, "undecided": None,
           "k_in_flow": bool(k_in_flow)}
    if one_wall_law is not None:
        tie = one_wall_law["K_slowest"]["velocity_um_s"]
        out["one_wall_law"] = {
            **{k: one_wall_law[k] for k in ("K_moves_by", "moves", "static_K_consistent",
                                            "z", "K_slowest", "K_static")},
            "tie_velocity_um_s": tie, "tested": tested_hypothesis(tie),
            "refuted": not one_wall_law["static_K_consistent"],
            "rh_mismatch_pct": one_wall_law.get("rh_mismatch_pct")}
    out["overall"] = overall_label(out)
    if status == "gap":
        out["refuted"], out["undecided"] = _refuted_and_undecided(out)
    return out


def tested_hypothesis(tie_velocity_um_s) -> str:
    """What the static-K check tests, in words: the conjunction it can refute."""
    return (f"one wall law (the column's wall friction is the slider's, level and slope) "
            f"with K continuous from rest to the slowest column velocity "
            f"({tie_velocity_um_s:g} µm/s)")


def _refuted_and_undecided(findings):
    """``(refuted, undecided)`` in words, for a gap (see :func:`decide`)."""
    wall = findings.get("one_wall_law")
    free = (f"K or µ with a free column level: LOO favours {findings['favoured']}"
            if findings["separable"] else
            "K or µ: cannot separate from force data (K·µ is one product)")
    if findings.get("k_in_flow") and findings["separable"]:
        # the wall stresses measured K in flow: nothing the forces left open stays open
        return (wall["tested"] if wall is not None and wall["refuted"] else None), None
    if wall is None:
        return None, free
    tie = wall["tie_velocity_um_s"]
    if wall["refuted"]:
        return wall["tested"], (
            f"{free}; a column friction level of its own, a K that moves and meets the "
            f"static K below {tie:g} µm/s, and a constant flowing K ≠ static K give the "
            "same column forces")
    return None, (f"{free}; a K that moves and meets the static K at {tie:g} µm/s, and "
                  "a column friction that differs from the slider's in slope only, give "
                  "the same column forces")


def overall_label(findings) -> str:
    """The verdict in one label of :data:`VERDICT_LABELS`.

    - ``no gap`` / ``inconclusive``: the status when there is no clear gap;
    - :data:`REFUTED` (``one wall law refuted``): a gap, and the
      one-wall-law reading fails its test (K(V_slowest) = p/µ_slider does
      not meet the static K). That refutes one wall law *with* K continuous
      from rest to the slowest column velocity, not the wall law alone: a
      column friction level of its own, a K that moves and meets the static
      K below that velocity, and a constant flowing K ≠ static K give the
      same column forces, so K or µ stays undecided (``findings["k_or_mu"]``
      says what LOO adds with a free level);
    - with the test passed: the LOO comparison's favourite when it separates
      the two (free column level), else ``cannot separate``: a K that moves
      and meets the static K, and a column friction that differs from the
      slider's in slope only, give the same forces;
    - with wall-stress data (``k_in_flow``), which measure the flowing K: the LOO
      favourite wherever it separates, before the static-K check (the check
      refutes one reading; the wall stresses tell the remaining ones apart).
    """
    if findings["status"] != "gap":
        return findings["status"]
    if findings.get("k_in_flow") and findings["favoured"]:
        return findings["favoured"]
    wall = findings.get("one_wall_law")
    if wall is not None and not wall["static_K_consistent"]:
        return REFUTED
    return findings["favoured"] or "cannot separate"


def short_verdict(findings) -> str:
    """A short form of the verdict, for the sensitivity table."""
    label = findings.get("overall") or overall_label(findings)
    if findings["status"] != "gap":
        return findings["status"]
    if label == "cannot separate":
        return "gap; cannot separate K and µ"
    if label == REFUTED:
        return "gap; one wall law with continuous K refuted, K or µ undecided"
    return f"gap; favours {label}"
