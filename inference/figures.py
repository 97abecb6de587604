"""Figures of a fit: data with posterior-predictive bands on physical axes.

One figure per observed variable, on the paper's axes with units:

- column: force [N] against height [mm] (Fig. 1b), or against velocity
  [µm/s] when the velocity varies (Fig. 2a), one curve per direction/RH;
- slider: µ against velocity (Fig. 3a);
- stick-slip: F_max and F_min [N] against velocity (Fig. 2b), and the
  inverted µs against stick time (Fig. 3b);
- slider stick-slip (``slider_stickslip.png``): each cycle's F_max in time
  order with its posterior-predictive band, and F_max / F_N against the
  observed stick time with the fitted µs0 + βs·log10 t;
- tripod: sliding angles [deg]; static Janssen: force against height;
- a pair plot of the parameters;
- ``runs_NAME.png`` for each pooled parameter (``--pool``): the runs' values with their
  intervals beside the population band (:func:`.pooling.figures.forest_figure`);
- ``adequacy.png``: standardized residuals against the covariate of each
  observed variable, and the LOO-PIT histogram, titled with the adequacy
  verdict (:mod:`.adequacy`). When the model misfits, every figure carries a
  red "model misfit" note;
- ``trace_<name>.png`` for each raw force record (trace) among the inputs:
  the record with the slips the detector found (:func:`trace_figure`).

Bands are the 3 %–97 % (or ``ci_prob``) quantiles of the posterior
predictive at each observed point, joined along the x axis.
"""

import textwrap
from pathlib import Path

import numpy as np
from janssen.models.constants import PAPER
from janssen.models.friction import force_min_level, mu_static_aged
from janssen.models.scene_stickslip import slider_stick_times

from .events import reduce_trace
from .loading import sniff_kind
from .plotting import group_labels, pyplot
from .pooling.figures import forest_figure

__all__ = ["fit_figures", "trace_figure", "PPC_GROUP"]

PPC_GROUP = "posterior_predictive"

# observed variable -> (x column, x label, log x?, y transform, y label, grouping columns)
_AXES = {
    "obs_column": ("height_mm", "height H [mm]", False, np.exp, "force F [N]",
                   ("direction", "velocity_um_s", "rh_pct")),
    "obs_slider": ("velocity_um_s", "velocity V [µm/s]", True, None, "friction µ [-]",
                   ("rh_pct",)),
    "obs_stickslip": ("velocity_um_s", "velocity V [µm/s]", True, np.exp,
                      "force at slip F_max [N]", ("rh_pct",)),
    "obs_static_janssen": ("height_mm", "height H [mm]", False, np.exp, "force F [N]",
                           ("direction",)),
    "obs_wall_stress": ("sensor_height_mm", "sensor height z above the piston [mm]", False,
                        lambda log_pa: np.exp(log_pa) * 1e-3, "wall normal stress σ_rr [kPa]",
                        ("velocity_um_s", "direction", "height_mm", "rh_pct")),
}


def _draws(tree, name):
    """Posterior-predictive draws of ``name`` as (samples, points)."""
    da = tree[PPC_GROUP][name]
    return np.asarray(da).reshape(-1, da.shape[-1])


def _levels(ci_prob):
    """The quantiles of a band: its lower end, the median, its upper end."""
    return [(1 - ci_prob) / 2, 0.5, (1 + ci_prob) / 2]


def _band_plot(ax, x, y_obs, draws, *, ci_prob, logx, label, color):
    lo, med, hi = np.quantile(draws, _levels(ci_prob), axis=0)
    order = np.argsort(x)
    ax.fill_between(x[order], lo[order], hi[order], color=color, alpha=0.25, lw=0)
    ax.plot(x[order], med[order], color=color, lw=1)
    ax.plot(x, y_obs, "o", ms=3.5, color=color, label=label)
    if logx:
        ax.set_xscale("log")


def _force_min_panel(ax, tree, frame, steady, constants):
    """The observed F_min, the fitted level F_min(V) and the steady rows on it.

    Steady rows carry no F_min (nothing slips); they are marked at the fitted
    level, where the model puts the start of a loading that never ends.
    """
    ax.plot(frame["velocity_um_s"], frame["force_min_N"], "v", ms=3.5, color="0.4",
            label="F_min (observed)")
    post = tree["posterior"]
    velocities = np.concatenate([frame["velocity_um_s"].to_numpy(float)] + (
        [steady["velocity_um_s"].to_numpy(float)] if steady is not None else []))
    if "f_min" in post:
        slope = float(post["f_min_slope"].mean()) if "f_min_slope" in post else 0.0
        f_min = float(post["f_min"].mean())
        grid = np.geomspace(velocities.min(), velocities.max(), 50)
        ax.plot(grid, force_min_level(grid, f_min=f_min, f_min_slope=slope,
                                      constants=constants),
                "-", lw=0.8, color="0.4", label="F_min(V), fitted level")
    else:  # one F_min taken as known (or per row): its median, flat in V
        f_min, slope = float(frame["force_min_N"].median()), 0.0
    if steady is not None and len(steady):
        v = steady["velocity_um_s"].to_numpy(float)
        given = steady["force_min_N"].to_numpy(float) if "force_min_N" in steady \
            else np.full(len(steady), np.nan)
        y = np.where(np.isfinite(given), given,
                     force_min_level(v, f_min=f_min, f_min_slope=slope, constants=constants))
        ax.plot(v, y, "x", color="C3", label="steady sliding (no slip)")


def _observed_figure(plt, tree, name, frame, ci_prob, constants, x_col=None, steady=None):
    x_default, xlabel, logx, transform, ylabel, groupers = _AXES[name]
    x_col = x_col or x_default
    if name == "obs_column" and frame["velocity_um_s"].nunique() > 1 \
            if "velocity_um_s" in frame else False:
        x_col, xlabel, logx = "velocity_um_s", "velocity V [µm/s]", True
        groupers = ("direction", "height_mm", "rh_pct")
    draws = _draws(tree, name)
    y_obs = np.asarray(tree["observed_data"][name])
    if transform is not None:
        draws, y_obs = transform(draws), transform(y_obs)
    fig, ax = plt.subplots(figsize=(5.5, 4))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    x = frame[x_col].to_numpy(dtype=float)
    for i, (mask, label) in enumerate(group_labels(frame, groupers)):
        _band_plot(ax, x[mask], y_obs[mask], draws[:, mask], ci_prob=ci_prob, logx=logx,
                   label=label or "data", color=colors[i % len(colors)])
    if name == "obs_stickslip":
        _force_min_panel(ax, tree, frame, steady, constants)
    if x_col == "height_mm":
        # The hydrostatic weight W(H) = ρgπR²H separates ε = +1 from ε = −1.
        grid = np.linspace(0, x.max(), 50)
        ax.plot(grid, constants.weight_per_height_N_m * grid * 1e-3, "k--", lw=0.8,
                label="hydrostatic W(H)")
    if name == "obs_wall_stress":
        _wall_reference(ax, frame, constants)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(f"{name[4:]}: data and {100 * ci_prob:g}% posterior predictive")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def _wall_reference(ax, frame, constants):
    """ρ g (H − z) [kPa], the vertical stress at rest without wall friction: the stress a
    wall with K = 1 and µ = 0 would read; the data's gap to it is K and the friction."""
    height = frame["height_mm"].max()
    grid = np.linspace(0, height, 50)
    rho_g = constants.bulk_density_kg_m3 * constants.gravity_m_s2
    ax.plot(grid, rho_g * (height - grid) * 1e-6, "k--", lw=0.8,
            label=f"ρg(H − z), H = {height:g} mm")


def _tripod_figure(plt, tree, frame, ci_prob):
    draws = _draws(tree, "obs_tripod").ravel()
    fig, ax = plt.subplots(figsize=(5.5, 4))
    ax.hist(draws, bins=50, density=True, alpha=0.4, label="posterior predictive")
    ax.hist(frame["tilt_deg"], bins=15, density=True, histtype="step", lw=2, label="data")
    ax.set_xlabel("sliding angle θ [deg]")
    ax.set_ylabel("density [1/deg]")
    ax.set_title("tripod sliding angles")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def _aging_band(ax, t, mu0, beta, levels, *, label, **style):
    """The posterior band and median of ``µs0 + βs·log10 t`` from draws ``mu0``, ``beta``,
    over the stick times ``t`` [s] and 0.3 decade beyond them."""
    grid = np.logspace(np.log10(t.min()) - 0.3, np.log10(t.max()) + 0.3, 100)
    curves = mu_static_aged(grid[None, :], mu_s0=mu0[:, None], beta_s=beta[:, None])
    lo, med, hi = np.quantile(curves, levels, axis=0)
    ax.fill_between(grid, lo, hi, alpha=0.25, lw=0, **style)
    ax.plot(grid, med, lw=1, label=label, **style)


def _aging_figure(plt, tree, frame, constants, ci_prob):
    """Inverted µs against stick time (the paper's Fig. 3b), with posterior spread."""
    mu = np.asarray(tree["posterior"]["mu_s_inverted"])
    mu = mu.reshape(-1, mu.shape[-1])
    t = ((frame["force_max_N"] - frame["force_min_N"])
         / (constants.stiffness_N_m * frame["velocity_um_s"] * 1e-6)).to_numpy()
    fig, ax = plt.subplots(figsize=(5.5, 4))
    levels = _levels(ci_prob)
    lo, med, hi = np.quantile(mu, levels, axis=0)
    ax.errorbar(t, med, yerr=[med - lo, hi - med], fmt="o", ms=3.5, capsize=2,
                label="inverted from F_max (spread from K)")
    post = tree["posterior"]
    if "beta_s" in post:
        _aging_band(ax, t, np.asarray(post["mu_s0"]).ravel(), np.asarray(post["beta_s"]).ravel(),
                    levels, label="µs0 + βs log10 t (posterior)")
    ax.set_xscale("log")
    ax.set_xlabel("stick time t [s]")
    ax.set_ylabel("static friction µs [-]")
    ax.set_title("aging of the static friction")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def _slider_stickslip_figure(plt, tree, frame, ci_prob):
    """A slider's cycles: F_max in time order with the posterior predictive (left), and
    µ = F_max / F_N against the observed stick time (F_max − F_min)/(kV) with the fitted
    strength law µs0 + βs·log10 t (right; Heslot et al. 1994, Fig. 4)."""
    levels = _levels(ci_prob)
    draws = np.exp(_draws(tree, "obs_slider_stickslip"))
    f_max = np.exp(np.asarray(tree["observed_data"]["obs_slider_stickslip"]))
    order = frame["cycle"].to_numpy(float) if "cycle" in frame else np.arange(len(frame),
                                                                             dtype=float)
    records = frame["record"].to_numpy() if "record" in frame else np.zeros(len(frame))
    fig, (ax_c, ax_t) = plt.subplots(1, 2, figsize=(10, 4))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    lo, med, hi = np.quantile(draws, levels, axis=0)
    for i, record in enumerate(np.unique(records)):
        mask, color = records == record, colors[i % len(colors)]
        ax_c.fill_between(order[mask], lo[mask], hi[mask], color=color, alpha=0.25, lw=0,
                          step="mid")
        ax_c.plot(order[mask], f_max[mask], "o", ms=2.5, color=color,
                  label="F_max (observed)" if i == 0 else None)
    ax_c.set_xlabel("cycle" if "cycle" in frame else "row")
    ax_c.set_ylabel("force at slip F_max [N]")
    ax_c.set_title(f"cycles and {100 * ci_prob:g}% posterior predictive")
    ax_c.legend(fontsize=7)

    load = frame["normal_load_N"].to_numpy(float)
    t = slider_stick_times(frame)
    ok = t > 0
    ax_t.plot(t[ok], f_max[ok] / load[ok], "o", ms=2.5, color=colors[0],
              label="F_max / F_N at the observed stick time")
    post = tree["posterior"]
    # pooled runs (--pool mu_s0_slider): the band of the population median; the runs'
    # own levels are in runs_mu_s0_slider.png
    pooled = "mu_s0_slider_pop_mean" in post
    mu0 = np.asarray(post["mu_s0_slider_pop_mean" if pooled else "mu_s0_slider"]).ravel()
    beta = np.asarray(post["beta_s_slider"]).ravel() if "beta_s_slider" in post \
        else np.zeros_like(mu0)
    if ok.any():
        _aging_band(ax_t, t[ok], mu0, beta, levels, color=colors[1],
                    label=f"{'population median ' if pooled else ''}µs0 + βs log10 t "
                          f"({100 * ci_prob:g}% posterior)")
    ax_t.set_xscale("log")
    ax_t.set_xlabel("stick time t [s]")
    ax_t.set_ylabel("µ = F / F_N [-]")
    ax_t.set_title("strength against stick time")
    ax_t.legend(fontsize=7)
    fig.tight_layout()
    return fig


def _pair_figure(plt, tree, names):
    """Corner plot of up to 8 parameters: histograms on the diagonal, draws below.

    A column shares its x axis and a row its y axis, so each is labelled once
    (bottom row, left column). Only the lower triangle's axes are made, and the
    margins are fixed rather than found by ``tight_layout``: both halved the
    time of this figure, most of a stick-slip fit's figures (2.9 s of 4.2 s
    for 8 parameters, made and saved; ``python -m cProfile`` of ``janssen fit
    data/stickslip.csv --out``), without changing what it shows.
    """
    from matplotlib.ticker import MaxNLocator  # with pyplot, on first use (plotting.pyplot)

    names = [n for n in names if n in tree["posterior"]][:8]
    n = len(names)
    size = 1.6 * n + 1
    fig = plt.figure(figsize=(size, size))
    fig.subplots_adjust(left=0.9 / size + 0.02, bottom=0.7 / size + 0.02, right=0.98,
                        top=1 - 0.45 / size, wspace=0.08, hspace=0.08)
    grid = fig.add_gridspec(n, n)
    values = {k: np.asarray(tree["posterior"][k]).ravel() for k in names}
    column_axes, row_axes = {}, {}
    for i, a in enumerate(names):
        for j, b in enumerate(names[: i + 1]):
            ax = fig.add_subplot(grid[i, j], sharex=column_axes.get(j),
                                 sharey=row_axes.get(i) if j < i else None)
            column_axes.setdefault(j, ax)
            ax.xaxis.set_major_locator(MaxNLocator(3))
            ax.tick_params(labelsize=6)
            if i == j:  # counts: no y axis worth reading
                ax.hist(values[a], bins=30, color="C0", alpha=0.7)
                ax.tick_params(left=False, labelleft=False)
            else:
                row_axes.setdefault(i, ax)
                ax.plot(values[b], values[a], ".", ms=1, alpha=0.3, color="C0")
                ax.yaxis.set_major_locator(MaxNLocator(3))
            if i == n - 1:
                ax.set_xlabel(b, fontsize=8)
            else:
                ax.tick_params(labelbottom=False)
            if j == 0 and i != j:
                ax.set_ylabel(a, fontsize=8)
            elif i != j:
                ax.tick_params(labelleft=False)
    fig.suptitle("posterior pair plot")
    return fig


def _adequacy_figure(plt, residuals, adequacy):
    """Standardized residuals against each block's covariate, and the LOO-PIT histogram."""
    n = len(residuals)
    fig, axes = plt.subplots(1, n + 1, figsize=(3.6 * (n + 1), 3.4), squeeze=False)
    for ax, (name, r) in zip(axes[0], residuals.items(), strict=False):
        ax.axhspan(-2, 2, color="0.9", lw=0)
        ax.axhline(0, color="0.5", lw=0.8)
        ax.plot(r["x"], r["z"], "o", ms=3.5)
        if name in ("obs_slider", "obs_stickslip") or r["x_label"].startswith("velocity"):
            if np.all(r["x"] > 0) and r["x"].max() > 10 * r["x"].min():
                ax.set_xscale("log")
        ax.set_xlabel(r["x_label"])
        ax.set_ylabel(f"standardized residual ({r['unit']}) [-]")
        ax.set_title(name[4:], fontsize=9)
    pit = np.concatenate([r["pit"] for r in residuals.values()])
    ax = axes[0, -1]
    ax.hist(pit[np.isfinite(pit)], bins=np.linspace(0, 1, 11), density=True, alpha=0.6)
    ax.axhline(1, color="k", lw=0.8)
    ax.set_xlabel("LOO-PIT [-]")
    ax.set_ylabel("density [-]")
    ax.set_title("uniform if the model fits", fontsize=9)
    ok = adequacy.get("ok")
    fig.suptitle(_wrap(adequacy.get("verdict", "")), fontsize=8,
                 color="black" if ok else "C3")
    fig.tight_layout()
    return fig


def _wrap(text, width=110):
    return "\n".join(textwrap.wrap(text, width))


def _mark_misfit(fig, adequacy):
    """A red note in the corner of a figure of a fit whose model misfits."""
    if adequacy and adequacy.get("ok") is False:
        fig.text(0.01, 0.995, "model misfit (see adequacy.png)", color="C3", fontsize=7,
                 va="top", ha="left")


def trace_figure(path, *, constants=None, plt=None):
    """A force record with the slip events :func:`~.events.find_events` finds.

    Top: the whole record [N] against time [s], each complete cycle's fitted
    loading line, ``F_max`` (▼) at each slip onset and the force the cycle
    started from (▲). Bottom: the first cycles enlarged, samples shown. The
    title carries the summary's verdict (clean stick-slip at ``kV`` or not).
    """
    plt = plt or pyplot()
    result, usable, velocity = reduce_trace(path, constants=constants or PAPER)
    t = usable["time_s"].to_numpy()
    f = usable["force_N"].to_numpy()
    events, s = result.events, result.summary
    fig, axes = plt.subplots(2, 1, figsize=(11, 6.5))
    zoom = (t[0], t[-1])
    if len(events) >= 2:
        stick = events["t_stick_s"].to_numpy()
        slip = events["t_slip_s"].to_numpy()
        zoom = (slip[0] - 1.3 * stick[0], slip[min(5, slip.size - 1)] + 0.3 * stick[0])
    for ax, (lo, hi), samples in ((axes[0], (t[0], t[-1]), False), (axes[1], zoom, True)):
        inside = (t >= lo) & (t <= hi)
        ax.plot(t[inside], f[inside], ".-" if samples else "-", lw=0.5, ms=1.5, color="0.55",
                label="record")
        shown = events[(events["t_slip_s"] >= lo) & (events["t_slip_s"] <= hi)]
        start = shown["t_slip_s"] - shown["t_stick_s"]
        for t0, t1, f0, f1 in zip(start, shown["t_slip_s"], shown["force_start_fit_N"],
                                  shown["force_max_fit_N"], strict=True):
            ax.plot([t0, t1], [f0, f1], color="C0", lw=1)
        ax.plot(shown["t_slip_s"], shown["force_max_N"], "v", color="C3", ms=4,
                label="F_max at slip onset")
        ax.plot(start, shown["force_start_N"], "^", color="C2", ms=4,
                label="cycle start (previous F_min)")
        ax.set_xlim(lo, hi)
        ax.set_ylabel("force F [N]")
    axes[1].set_xlabel("time t [s]")
    axes[0].legend(fontsize=7, loc="upper right")
    axes[0].set_title(f"{getattr(path, 'name', path)}: V = {velocity:g} µm/s, "
                      f"{s['n_slips']} slips, {s['n_events']} complete cycles\n"
                      f"{s.get('verdict', result.regime)}", fontsize=8)
    axes[1].set_title("first cycles, samples shown; blue: fitted loading lines", fontsize=8)
    fig.tight_layout()
    return fig


def fit_figures(result, out_dir) -> list:
    """Write the figures of ``result`` into ``out_dir``; returns their paths."""
    plt = pyplot()
    spec, tree = result.spec, result.tree
    written = []

    def save(fig, stem):
        if stem != "adequacy":  # that one says it in its title
            _mark_misfit(fig, result.adequacy)
        path = out_dir / f"{stem}.png"
        fig.savefig(path, dpi=120)
        plt.close(fig)
        written.append(path)

    for name, frame in spec.observed.items():
        if name in _AXES:
            save(_observed_figure(plt, tree, name, frame, result.ci_prob, spec.constants,
                                 steady=spec.observed.get("steady_rows")), name[4:])
        elif name == "obs_tripod":
            save(_tripod_figure(plt, tree, frame, result.ci_prob), "tripod")
    if "obs_stickslip" in spec.observed and "mu_s_inverted" in tree["posterior"]:
        save(_aging_figure(plt, tree, spec.observed["obs_stickslip"], spec.constants,
                           result.ci_prob), "aging")
    if "obs_slider_stickslip" in spec.observed:
        save(_slider_stickslip_figure(plt, tree, spec.observed["obs_slider_stickslip"],
                                      result.ci_prob), "slider_stickslip")
    if len(spec.parameters) >= 2:
        save(_pair_figure(plt, tree, spec.parameters), "pairs")
    for name in (spec.pool.names if getattr(spec, "pool", None) else ()):
        if name in tree["posterior"]:
            save(forest_figure(plt, spec, tree, name, result.ci_prob), f"runs_{name}")
    if result.residuals:
        save(_adequacy_figure(plt, result.residuals, result.adequacy), "adequacy")
    for path in map(Path, getattr(result, "inputs", [])):
        if path.is_file() and sniff_kind(path) == "trace":
            save(trace_figure(path, constants=spec.constants, plt=plt), f"trace_{path.stem}")
    return written
