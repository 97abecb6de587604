"""Figures of ``janssen gap``: friction against velocity per model, and the gap's posterior.

- ``mu_velocity.png`` (the paper's Fig. 3a): µ [-] against V [µm/s], log x,
  one panel per model. The slider's data and its posterior law; the column's
  µ = p(V)/K per posterior draw (:func:`.column.column_friction`), with the
  column data inverted by the Janssen law (eq. 1) into p and divided by the
  model's posterior mean K. Bands are the ``ci_prob`` equal-tailed intervals.
  With ``--pool`` the curves are the population's (its median levels,
  :func:`.column.parameter_draws`) and each run's points have their own marker,
  labelled with the run.
- ``k_velocity.png``: K(V) = p(V)/µ_slider(V) under one wall law, its band
  at the column's velocities, and the static K (mean and band) marked.
- ``delta_b.png``: posterior of delta_b = b_slider − b_col (mu_differs) and
  of κ (K_moves), with 0 marked and the interval shaded.
"""

import numpy as np
from janssen.models import invert_janssen, mu_dynamic
from matplotlib.ticker import MaxNLocator

from ..plotting import group_labels, pyplot
from .column import column_friction, parameter_draws
from .data import GAP_LAWS

__all__ = ["gap_figures", "mu_velocity_figure", "delta_b_figure", "k_velocity_figure"]

_TITLES = {
    "shared": "shared: column µ = slider law",
    "K_moves": "K_moves: K(V)·µ_slider(V) / K",
    "mu_differs": "mu_differs: own b_col, K constant",
}


def _pretty(label):
    """``rh_pct=42, height_mm=77`` as ``RH 42 %, H 77 mm``."""
    if not label:
        return ""
    for key, (name, unit) in {"rh_pct": ("RH", " %"), "height_mm": ("H", " mm")}.items():
        parts = [f"{name} {p.split('=')[1]}{unit}" if p.startswith(key + "=") else p
                 for p in label.split(", ")]
        label = ", ".join(parts)
    return ", " + label


def _band(ax, x, draws, ci_prob, color, label, ls="-"):
    lo, med, hi = np.quantile(draws, [(1 - ci_prob) / 2, 0.5, (1 + ci_prob) / 2], axis=0)
    ax.fill_between(x, lo, hi, color=color, alpha=0.25, lw=0)
    ax.plot(x, med, color=color, lw=1.2, ls=ls, label=label)


def _grid(values, pad=0.1):
    lo, hi = np.log10(np.min(values)), np.log10(np.max(values))
    return np.logspace(lo - pad, hi + pad, 80)



#: Markers of the runs of a pooled fit (the slider's and the column's points).
_RUN_MARKERS = ("s", "o", "^", "v", "D", "P", "X", "<", ">")


def _runs(pool, kind, n):
    """``[(row mask, marker, label suffix)]`` of the runs of ``kind``'s ``n`` rows under
    the run plan ``pool`` (one group, no label, without pooling)."""
    if pool is None or kind not in pool.rows:
        return [(np.ones(n, bool), None, "")]
    rows = pool.rows[kind]
    return [(rows == r, _RUN_MARKERS[i % len(_RUN_MARKERS)], f" [{pool.labels[r]}]")
            for i, r in enumerate(dict.fromkeys(rows.tolist()))]


def _points(ax, x, y, groups, *, marker, color, label, mfc=None):
    """The data points, one marker per run (``groups`` of :func:`_runs`)."""
    for mask, run_marker, suffix in groups:
        ax.plot(x[mask], y[mask], run_marker or marker, ms=3, color=color, mfc=mfc,
                label=f"{label}{suffix}")


def _slider_panel(ax, post, fixed, frame, ci_prob, constants, pool=None):
    v = frame["velocity_um_s"].to_numpy(float)
    grid = _grid(v)
    for mask, label in group_labels(frame, ("rh_pct",)):
        rh = frame["rh_pct"].to_numpy(float)[mask][0] if "rh_pct" in frame else None
        law = mu_dynamic(grid[None, :], None if rh is None else np.full((1, grid.size), rh),
                         mu_ref=parameter_draws(post, fixed, "mu_ref_slider", column=True),
                         b=parameter_draws(post, fixed, "b_slider", column=True),
                         c_rh=parameter_draws(post, fixed, "c_rh_slider", column=True),
                         constants=constants)
        tag = f"slider{_pretty(label)}"
        _band(ax, grid, law, ci_prob, "0.35", f"{tag}: posterior", ls="--")
        _points(ax, v, frame["mu"].to_numpy(float),
                [(mask & m, mk, sx) for m, mk, sx in _runs(pool, "slider", len(frame))],
                marker="s", color="0.35", mfc="none", label=f"{tag}: data")


def _column_panel(ax, post, fixed, law, frame, ci_prob, constants, colors, fit_settings=None,
                  pool=None):
    v = frame["velocity_um_s"].to_numpy(float)
    grid = _grid(v, pad=0.05)
    p_data = invert_janssen(frame["force_N"].to_numpy(float),
                            frame["height_mm"].to_numpy(float) * 1e-3,
                            direction=frame["direction"].to_numpy(float), constants=constants)
    k_name = "K_dyn" if law == "K_moves" else "K"
    k_mean = float(np.mean(parameter_draws(post, fixed, k_name, column=True)))
    anchor = (fit_settings or {}).get("k_anchor_decades") or 0.0
    for i, (mask, label) in enumerate(group_labels(frame, ("rh_pct", "height_mm"))):
        rh = frame["rh_pct"].to_numpy(float)[mask][0] if "rh_pct" in frame else None
        mu, _ = column_friction(post, law, velocity_um_s=grid,
                                rh_pct=None if rh is None else np.full(grid.size, rh),
                                fixed=fixed, constants=constants, anchor_decades=anchor)
        color = colors[i % len(colors)]
        tag = f"column{_pretty(label)}"
        _band(ax, grid, mu, ci_prob, color, f"{tag}: p(V)/K")
        _points(ax, v, p_data / k_mean,
                [(mask & m, mk, sx) for m, mk, sx in _runs(pool, "column", len(frame))],
                marker="o", color=color, label=f"{tag}: data / K̄")


def mu_velocity_figure(result):
    """µ against V for the slider and the column under each model (Fig. 3a axes)."""
    plt = pyplot()
    fig, axes = plt.subplots(1, len(GAP_LAWS), figsize=(5.0 * len(GAP_LAWS), 4.4),
                             sharey=True)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, law in zip(axes, GAP_LAWS, strict=True):
        fit = result.fits[law]
        post, spec = fit.tree["posterior"], fit.spec
        _slider_panel(ax, post, spec.fixed, spec.observed["obs_slider"], result.ci_prob,
                      spec.constants, spec.pool)
        _column_panel(ax, post, spec.fixed, law, spec.observed["obs_column"], result.ci_prob,
                      spec.constants, colors, fit.timing.get("settings"), spec.pool)
        info = result.loo[law]
        ax.set_title(f"{_TITLES[law]}\nelpd_loo {info['elpd_loo']:.1f} ± {info['se']:.1f}",
                     fontsize=9)
        ax.set_xscale("log")
        ax.set_xlabel("velocity V [µm/s]")
        ax.grid(alpha=0.3, which="both", lw=0.4)
    axes[0].set_ylabel("friction coefficient µ [-]")
    axes[0].legend(fontsize=6, loc="upper left")
    fig.suptitle(f"wall friction against velocity; bands: {100 * result.ci_prob:g}% posterior",
                 fontsize=10)
    fig.tight_layout()
    return fig


def _posterior_panel(ax, draws, summary, ci_prob, xlabel, title, zero_label):
    draws = np.atleast_1d(np.asarray(draws, float)).ravel()
    ax.hist(draws, bins=50, density=True, color="C0", alpha=0.6)
    ax.axvspan(summary["ci_low"], summary["ci_high"], color="C0", alpha=0.12,
               label=f"{100 * ci_prob:g}% interval")
    ax.axvline(0.0, color="C3", ls="--", lw=1.2, label=zero_label)
    ax.axvline(summary["mean"], color="k", lw=1, label=f"mean {summary['mean']:.4f}")
    lo, hi = min(draws.min(), 0.0), max(draws.max(), 0.0)
    pad = 0.05 * (hi - lo) or 1e-3  # a fixed value: give the axis some width
    ax.set_xlim(lo - pad, hi + pad)
    ax.xaxis.set_major_locator(MaxNLocator(6))
    ax.set_xlabel(xlabel)
    ax.set_ylabel("posterior density")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7)


def delta_b_figure(result):
    """Posterior of delta_b (mu_differs) and κ (K_moves), with 0 marked."""
    plt = pyplot()
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.8))
    f, k = result.fits["mu_differs"], result.fits["K_moves"]
    post, fixed = f.tree["posterior"], f.spec.fixed
    delta_b = parameter_draws(post, fixed, "b_slider") - parameter_draws(post, fixed, "b_col")
    _posterior_panel(a, delta_b, result.delta_b, result.ci_prob,
                     "delta_b = b_slider − b_col [per decade of V]",
                     "the gap (mu_differs: K constant)", "0 (no gap)")
    kappa = parameter_draws(k.tree["posterior"], k.spec.fixed, "kappa")
    _posterior_panel(b, np.atleast_1d(kappa), result.kappa,
                     result.ci_prob, "κ = dlog10 K / dlog10 V [K(V) ∝ V^κ]",
                     "K(V) = K_dyn·(V/V_anchor)^κ (K_moves)", "0 (K constant)")
    fig.tight_layout()
    return fig


def k_velocity_figure(result):
    """K(V) = p(V)/µ_slider(V) under one wall law, with the static K marked."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.0, 4.2))
    d, w = result.wall_draws, result.one_wall_law
    v, k = d["velocity_um_s"], d["K"]
    lo, med, hi = np.quantile(k, [(1 - result.ci_prob) / 2, 0.5, (1 + result.ci_prob) / 2],
                              axis=0)
    ax.fill_between(v, lo, hi, color="C0", alpha=0.25, lw=0,
                    label=f"K(V) = p/µ_slider, {100 * result.ci_prob:g}% band")
    ax.plot(v, med, "o-", color="C0", ms=3, lw=1.2, label="K(V), posterior median")
    ks = w["K_static"]
    ax.axhspan(ks["ci_low"], ks["ci_high"], color="C3", alpha=0.15, lw=0)
    ax.axhline(ks["mean"], color="C3", ls="--", lw=1.2,
               label=f"static K = {ks['mean']:.3f} ({ks['source']})")
    ax.set_xscale("log")
    ax.set_xlabel("velocity V [µm/s]")
    ax.set_ylabel("stress redirection coefficient K [-]")
    verdict = "consistent" if w["static_K_consistent"] else "inconsistent"
    ax.set_title(f"one wall law: K moves by {w['K_moves_by']['mean']:+.3f}/decade; "
                 f"K(slowest) vs static K: z = {w['z']:+.1f} ({verdict})", fontsize=9)
    ax.grid(alpha=0.3, which="both", lw=0.4)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def gap_figures(result, out_dir) -> list:
    """Write the gap figures into ``out_dir``; returns their paths."""
    plt = pyplot()
    written = []
    makers = [("mu_velocity", mu_velocity_figure), ("delta_b", delta_b_figure)]
    if result.wall_draws:
        makers.append(("k_velocity", k_velocity_figure))
    for stem, make in makers:
        fig = make(result)
        path = out_dir / f"{stem}.png"
        fig.savefig(path, dpi=120)
        plt.close(fig)
        written.append(path)
    return written
