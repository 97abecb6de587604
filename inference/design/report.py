"""What ``janssen design`` prints and writes: the table, the JSON, design.csv, the figure.

The JSON is DESIGN.md §7's: ``target``, ``method``, ``candidates`` (menu order; each
with ``conditions``, ``eig`` and ``eig_se`` [nats], ``cost_h``, ``eig_per_h``, ``rank``,
and ``sd_now`` / ``sd_expected`` for a parameter target), ``recommended``,
``timing``; and what helps to read them: each candidate's ``estimator`` and
``ess_median``, ``notes``, ``from_prior``, and for the gap ``law_prior`` and today's
``verdict``. ``--out DIR`` writes ``design.csv`` (one row per candidate), ``design.json``
and ``design.png`` (EIG against the design variable, one curve per scene, cost on a
second axis), all or nothing (:func:`janssen.inference.output.atomic_directory`).
"""

import json
import math

from ..output import atomic_directory
from .menu import label

__all__ = ["design_json", "format_design_report", "design_rows", "write_design_outputs",
           "design_figure"]


def _finite(x):
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def design_json(result) -> dict:
    """The JSON object of DESIGN.md §7 (module docstring)."""
    cands = [{k: _finite(v) for k, v in c.items()} for c in result.candidates]
    out = {"target": result.target, "method": result.method, "candidates": cands,
           "recommended": result.recommended,
           "timing": {k: round(v, 3) for k, v in result.timing.items()},
           "notes": result.notes, "from_prior": result.from_prior}
    if result.law_prior:
        out["law_prior"] = result.law_prior
    for key in ("verdict", "verdict_short", "loo", "inputs"):
        if key in result.extra:
            out[key] = result.extra[key]
    if "summary" in result.extra and result.target in result.extra["summary"]:
        out["today"] = {k: result.extra["summary"][result.target][k]
                        for k in ("mean", "sd", "ci_low", "ci_high")}
    if "one_wall_law" in result.extra:
        out["one_wall_law"] = result.extra["one_wall_law"]
        out["today"] = result.extra["one_wall_law"]["difference"]
    return out


def _entropy(p):
    return -sum(x * math.log(x) for x in p if x > 0)


def _g(x, spec=".3g"):
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) \
        else format(x, spec)


def format_design_report(result) -> str:
    """The text report: today's state, the table in menu order, the recommendation."""
    gap = bool(result.law_prior)
    lines = [f"janssen design: target {result.target}, {len(result.candidates)} candidates, "
             f"{result.timing.get('wall_s', result.timing.get('design_s', 0)):.1f} s"]
    if gap:
        lines.append("today: " + ", ".join(f"P({law}) = {w:.3f}"
                                           for law, w in result.law_prior.items())
                     + " (pseudo-BMA weights of janssen gap's LOO); the most a measurement "
                     f"can tell: H = {_entropy(result.law_prior.values()):.3f} nats")
        if "verdict_short" in result.extra:
            lines.append(f"today's verdict: {result.extra['verdict_short']} (janssen gap "
                         "has the whole of it)")
    elif "one_wall_law" in result.extra:
        check = result.extra["one_wall_law"]
        d = check["difference"]
        lines.append(f"today: the one-wall-law check K(V_slowest) − K_static = {d['mean']:.4g} "
                     f"± {d['sd']:.2g} (94% interval {d['ci_low']:.4g} to {d['ci_high']:.4g}): "
                     + ("consistent" if check["static_K_consistent"] else "inconsistent")
                     + " with one wall law (janssen gap's check; the EIG is about this "
                       "difference)")
    elif "summary" in result.extra and result.target in result.extra["summary"]:
        s = result.extra["summary"][result.target]
        lines.append(f"today: {result.target} = {s['mean']:.4g} ± {s['sd']:.2g} "
                     f"(94% interval {s['ci_low']:.4g} to {s['ci_high']:.4g})")
    width = max(len(label(c["conditions"])) for c in result.candidates)
    after = "P(true law) after" if gap else "sd now → after"
    lines.append(f"{'rank':>4}  {'candidate':<{width}}  {'cost_h':>7}  {'EIG [nats]':>15}  "
                 f"{'EIG/h':>8}  {after:>16}  estimator")
    for c in result.candidates:
        eig = f"{c['eig']:.3f} ± {c['eig_se']:.3f}"
        tail = _g(c["p_true_law"]) if gap else \
            f"{_g(c['sd_now'])} → {_g(c['sd_expected'])}"
        lines.append(f"{c['rank']:>4}  {label(c['conditions']):<{width}}  "
                     f"{c['cost_h']:>7.2f}  {eig:>15}  {_g(c['eig_per_h']):>8}  "
                     f"{tail:>16}  {c['estimator']}")
    if result.recommended:
        total_h = sum(r["cost_h"] for r in result.recommended)
        lines.append(f"recommended ({len(result.recommended)} measurement(s), "
                     f"{total_h:.1f} h, EIG {result.recommended[-1]['eig_total']:.3f} nats):")
        for r in result.recommended:
            lines.append(f"  {label(r['conditions'])}: +{r['gain']:.3f} nats in "
                         f"{r['cost_h']:.2f} h")
    best = max(result.candidates, key=lambda c: c["eig"])
    lines.append(f"most informative regardless of cost: {label(best['conditions'])} "
                 f"({best['eig']:.3f} ± {best['eig_se']:.3f} nats, {best['cost_h']:.1f} h)")
    lines.append(f"method: {result.method}")
    lines += [f"note: {n}" for n in result.notes]
    return "\n".join(lines)


def design_rows(result) -> list:
    """One flat dict per candidate (design.csv's rows)."""
    picked = {r["index"]: k + 1 for k, r in enumerate(result.recommended)}
    rows = []
    for i, c in enumerate(result.candidates):
        row = dict(c["conditions"])
        row.update({k: c.get(k) for k in ("eig", "eig_se", "cost_h", "eig_per_h", "rank",
                                          "sd_now", "sd_expected", "estimator",
                                          "ess_median") if k in c})
        if "p_true_law" in c:
            row["p_true_law"] = c["p_true_law"]
        row["recommended"] = picked.get(i, "")
        rows.append(row)
    return rows


_X = (("velocity_um_s", "velocity V [µm/s]"), ("height_mm", "column height H [mm]"))


def _curve_key(cond, x):
    other = [f"{cond[k]:g} % RH" for k in ("rh_pct",) if k in cond and x != "rh_pct"]
    if x == "velocity_um_s" and cond["scene"] == "wall_stress" and "sensor_height_mm" in cond:
        other.append(f"sensor {cond['sensor_height_mm']:g} mm")
    return ", ".join([cond["scene"], *other])


def design_figure(result):
    """EIG against the design variable, one curve per scene (and humidity), error bars
    the EIG's se; the cost on a second (log) axis, dashed; the recommended circled."""
    # matplotlib only when a figure is drawn
    import matplotlib.pyplot as plt

    panels = []
    for x, xlabel in _X:
        groups = {}
        for i, c in enumerate(result.candidates):
            cond = c["conditions"]
            variable = "velocity_um_s" if "velocity_um_s" in cond else (
                "height_mm" if "height_mm" in cond else None)
            if variable == x:
                groups.setdefault(_curve_key(cond, x), []).append(i)
        if groups:
            panels.append((x, xlabel, groups))
    fig, axes = plt.subplots(1, max(len(panels), 1), figsize=(6.8 * max(len(panels), 1), 5.6),
                             squeeze=False, sharey=True)
    picked = {r["index"] for r in result.recommended}
    unit = "which law holds" if result.law_prior else result.target
    for ax, (x, xlabel, groups) in zip(axes[0], panels, strict=False):
        cost_ax = ax.twinx()
        for k, (name, idx) in enumerate(sorted(groups.items())):
            idx = sorted(idx, key=lambda i: result.candidates[i]["conditions"][x])
            xs = [result.candidates[i]["conditions"][x] for i in idx]
            eig = [result.candidates[i]["eig"] for i in idx]
            se = [result.candidates[i]["eig_se"] for i in idx]
            color = f"C{k}"
            ax.errorbar(xs, eig, yerr=se, marker="o", color=color, capsize=3, label=name)
            cost_ax.plot(xs, [result.candidates[i]["cost_h"] for i in idx], ls="--",
                         marker="x", color=color, alpha=0.6)
            for i, xv, e in zip(idx, xs, eig, strict=True):
                if i in picked:
                    ax.plot(xv, e, marker="o", ms=16, mfc="none", mec="k", mew=1.5)
        if x == "velocity_um_s":
            ax.set_xscale("log")
        cost_ax.set_yscale("log")
        ax.set_xlabel(xlabel)
        ax.set_ylabel(f"expected information gain about {unit} [nats]")
        ax.yaxis.set_tick_params(labelleft=True)
        cost_ax.set_ylabel("cost [lab hours] (dashed)")
        ax.axhline(0, color="0.7", lw=0.8)
        ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2,
                  title="solid: EIG ± se (left axis); dashed ×: cost (right axis); "
                        "circled: recommended", title_fontsize=8, frameon=False)
    axes[0][0].set_title(f"janssen design: target {result.target}", loc="left")
    fig.tight_layout()
    return fig


def write_design_outputs(result, out_dir) -> list:
    """``design.csv``, ``design.json`` and ``design.png`` into ``out_dir``, all or nothing."""
    # pandas and matplotlib only when outputs are written
    import matplotlib.pyplot as plt
    import pandas as pd

    names = ["design.csv", "design.json", "design.png"]
    with atomic_directory(out_dir) as tmp:
        pd.DataFrame(design_rows(result)).to_csv(tmp / "design.csv", index=False)
        (tmp / "design.json").write_text(json.dumps(design_json(result), indent=2) + "\n")
        fig = design_figure(result)
        fig.savefig(tmp / "design.png", dpi=120)
        plt.close(fig)
    return names
