"""``janssen benchmark``: error of each engine against its run time (DESIGN.md §5).

For each scene (the bundled files: column, slider, stickslip, tripod, static
Janssen) and each engine over a range of budgets (NUTS draws, Laplace draws,
ADVI iterations, grid points per dimension), the benchmark reports

- the error of the posterior means in units of the reference posterior sd,
  ``|mean − mean_ref| / sd_ref``, worst over the reported parameters;
- the relative error of the sds, ``|sd / sd_ref − 1|``, worst likewise;
- the wall time with compilation (a fresh model, everything the engine does)
  and without it (minus the same engine's fixed cost, measured at its
  smallest budget on the same scene).

The reference posterior is the grid quadrature for scenes with at most three
free dimensions and a long multi-chain NUTS run otherwise. scipy's
``curve_fit`` on the same forward model (noise not modelled, ``K`` fixed at
its prior centre where only ``K·µ`` is identified) is the non-Bayesian
baseline: its point estimate ± ``sqrt(diag(pcov))`` is scored like a
posterior mean ± sd.

Its speed section (:func:`speed_table`, ``speed.json``, docs/speed.md) reproduces issue
16's table in one run: the default ``janssen fit --json`` against the plain PyMC script
a user would write for the same model and data (:func:`plain_pymc_script`), pair by
pair, then the stick-slip fit and the SBC runs, every one a subprocess timed in wall and
CPU seconds, interleaved round by round, each with the load average before it.
It also writes the stability report (:mod:`.stability`).

Outputs in ``--out``: ``benchmark.csv`` (one row per scene, engine and
budget), ``benchmark_parameters.csv`` (per parameter), ``error_vs_time.png``,
``speed.json``, ``stability.csv``. ``--quick`` uses tiny budgets (CI).
"""

import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd
from janssen.data import path as data_path
from janssen.models.constants import PAPER
from janssen.models.janssen import invert_janssen, log_janssen_force
from janssen.models.priors import DEFAULT_PRIORS
from janssen.models.scenes import build_model
from janssen.models.stick import solve_stick_time
from scipy.optimize import curve_fit

from ..engines import GRID_MAX_DIM, grid_quadrature, run_engine
from ..gap.timing import time_gap
from ..loading import load_datasets
from ..output import atomic_directory
from .stability import format_stability, run_stability

__all__ = ["BENCHMARK_SCENES", "BUDGETS", "QUICK_BUDGETS", "run_benchmark", "plain_pymc_script",
           "time_commands", "speed_table", "format_speed", "SPEED_TARGETS", "curve_fit_baseline",
           "write_benchmark"]

#: Scene name -> bundled files fitted together.
BENCHMARK_SCENES = {
    "column": ("column_height_16um.csv",),
    "slider": ("slider_rh40.csv",),
    "stickslip": ("stickslip.csv",),
    "tripod": ("tripod.csv",),
    "static": ("static_janssen.csv",),
}

#: Engine -> budgets (nuts/nutpie/laplace: draws per chain; advi: iterations;
#: grid: points per dimension). The first budget is also the fixed-cost probe.
BUDGETS = {
    "nuts": (100, 300, 1000, 3000),
    "nutpie": (300, 3000),
    "laplace": (100, 1000, 10000),
    "advi": (1000, 3000, 10000, 30000),
    "advi_cold": (3000, 30000),
    "grid": (9, 17, 33),
}
QUICK_BUDGETS = {
    "nuts": (60,),
    "laplace": (200,),
    "advi": (300,),
    "grid": (9,),
}
#: Budget that measures an engine's fixed cost (compile and set-up).
PROBE = {"nuts": 5, "nutpie": 5, "laplace": 2, "advi": 2, "advi_cold": 2, "grid": 3}
#: Reference NUTS run for scenes the grid cannot hold: (chains, draws).
REFERENCE_NUTS = (4, 5000)
QUICK_REFERENCE_NUTS = (2, 300)
CHAINS = 2


def _build(files):
    datasets = load_datasets([data_path(f) for f in files])
    return datasets, build_model(datasets)


def _moments(tree, names):
    post = tree["posterior"]
    out = {}
    for n in names:
        v = np.asarray(post[n], float).reshape(-1)
        out[n] = (float(v.mean()), float(v.std(ddof=1)))
    return out


def _run(files, engine, budget, seed):
    """One engine run on a fresh model: moments, wall time and diagnostics."""
    _, spec = _build(files)
    kw = {"draws": 1000, "chains": CHAINS}
    if engine in ("nuts", "nutpie", "laplace"):
        kw["draws"] = budget
    elif engine in ("advi", "advi_cold"):
        # advi_cold: PyMC's defaults from the data-driven start, for comparison.
        kw.update(iterations=budget, warm=engine == "advi")
        engine = "advi"
    elif engine == "grid":
        kw["points_per_dim"] = budget
    start = time.perf_counter()
    tree, timing = run_engine(spec.model, engine=engine, seed=seed,
                              initvals=spec.chain_initvals(CHAINS, seed), **kw)
    wall = time.perf_counter() - start
    divergences = 0
    if "sample_stats" in tree.children and "diverging" in tree["sample_stats"]:
        divergences = int(np.asarray(tree["sample_stats"]["diverging"]).sum())
    return _moments(tree, spec.parameters), wall, divergences, timing


def reference_posterior(files, *, quick=False, seed=1):
    """``({name: (mean, sd)}, label, seconds)`` of the reference posterior of a scene."""
    _, spec = _build(files)
    d = sum(int(np.size(v)) for v in spec.model.initial_point().values())
    start = time.perf_counter()
    if d <= GRID_MAX_DIM:
        n = {1: 2001, 2: 301, 3: 81}[d] if not quick else {1: 401, 2: 81, 3: 31}[d]
        grid = grid_quadrature(spec.model, points_per_dim=n, initvals=spec.initvals)
        moments = {k: v for k, v in grid.moments().items() if k in spec.parameters}
        return moments, f"grid {n}^{d}", time.perf_counter() - start
    chains, draws = QUICK_REFERENCE_NUTS if quick else REFERENCE_NUTS
    tree, _ = run_engine(spec.model, engine="nuts", draws=draws, chains=chains, seed=seed,
                         tune=1000 if not quick else None,
                         initvals=spec.chain_initvals(chains, seed))
    return (_moments(tree, spec.parameters), f"nuts {chains}x{draws}",
            time.perf_counter() - start)


# ---------------------------------------------------------------------------
# curve_fit: the non-Bayesian baseline
# ---------------------------------------------------------------------------


def curve_fit_baseline(files, *, k_fixed=None):
    """scipy ``curve_fit`` of the scene's forward model; ``({name: (value, se)}, s)``.

    The products ``K·µ`` are fitted; ``µ`` is reported as ``product / K``
    with ``K`` fixed at its prior centre (curve_fit cannot split them); noise
    scales are not estimated. Standard errors are ``sqrt(diag(pcov))``.
    """
    datasets, _ = _build(files)
    f = datasets[0].frame
    kind = datasets[0].kind
    c = PAPER
    k0 = k_fixed or DEFAULT_PRIORS["K"].center()
    start = time.perf_counter()
    out = {}
    if kind in ("column", "static_janssen"):
        h, eps = f["height_mm"].to_numpy() * 1e-3, f["direction"].to_numpy()
        y = np.log(f["force_N"].to_numpy())
        p0 = float(np.nanmedian(invert_janssen(f["force_N"], h, direction=eps)))
        popt, pcov = curve_fit(lambda _, p: log_janssen_force(h, p=p, direction=eps),
                               h, y, p0=[p0])
        se = math.sqrt(pcov[0, 0])
        prod, mu = ("p", "mu_d_ref") if kind == "column" else ("p_static", "mu_s_static")
        out[prod] = (float(popt[0]), se)
        out[mu] = (float(popt[0]) / k0, se / k0)
    elif kind == "slider":
        dec = np.log10(f["velocity_um_s"].to_numpy() / c.v_ref_um_s)
        popt, pcov = curve_fit(lambda x, a, b: a + b * x, dec, f["mu"].to_numpy())
        se = np.sqrt(np.diag(pcov))
        out = {"mu_ref_slider": (popt[0], se[0]), "b_slider": (popt[1], se[1])}
    elif kind == "tripod":
        theta = f["tilt_deg"].to_numpy()
        popt, pcov = curve_fit(lambda x, mu: np.degrees(np.arctan(mu)) + 0 * x,
                               np.arange(len(theta)), theta, p0=[0.17])
        out = {"mu_s_static": (float(popt[0]), math.sqrt(pcov[0, 0]))}
    elif kind == "stickslip":
        st = f[f["force_max_N"].notna() & ~f["regime"].eq("steady")] if "regime" in f else f
        v, fmin = st["velocity_um_s"].to_numpy(), st["force_min_N"].to_numpy()
        h = st["height_mm"].to_numpy() * 1e-3 if "height_mm" in st else 0.077

        def model(_, p_s0, q_s):
            sol = solve_stick_time(velocity_um_s=v, force_min_N=fmin, height_m=h,
                                   p_s0=p_s0, q_s=max(q_s, 0.0))
            # No slip predicted: F_max = F_min (the model's zero-amplitude limit).
            return np.log(np.where(np.isfinite(sol.force_max_N), sol.force_max_N, fmin))

        popt, pcov = curve_fit(model, v, np.log(st["force_max_N"].to_numpy()),
                               p0=[0.135, 0.02])
        se = np.sqrt(np.diag(pcov))
        out = {"p_s0": (popt[0], se[0]), "mu_s0": (popt[0] / k0, se[0] / k0),
               "beta_s": (popt[1] / k0, se[1] / k0)}
    return ({k: (float(a), float(b)) for k, (a, b) in out.items()},
            time.perf_counter() - start)


# ---------------------------------------------------------------------------
# scoring, table, figure
# ---------------------------------------------------------------------------


def _score(moments, reference):
    rows = []
    for name, (m_ref, s_ref) in reference.items():
        if name not in moments:
            continue
        m, s = moments[name]
        rows.append({"parameter": name, "mean": m, "sd": s, "ref_mean": m_ref,
                     "ref_sd": s_ref, "mean_err_sd": abs(m - m_ref) / s_ref,
                     "sd_rel_err": abs(s / s_ref - 1.0)})
    return rows


def _worst(rows, key):
    if not rows:
        return float("nan"), ""
    r = max(rows, key=lambda r: r[key])
    return r[key], r["parameter"]


def format_benchmark(rows) -> str:
    """The benchmark rows as an aligned text table (failed engines say so)."""
    head = (f"{'scene':<10}{'engine':<10}{'budget':>7}{'wall_s':>9}{'excl_s':>9}"
            f"{'mean_err[sd]':>14}{'sd_rel_err':>12}  worst (mean / sd)")
    lines = [head, "-" * len(head)]
    for r in rows:
        if r.get("error"):
            lines.append(f"{r['scene']:<10}{r['engine']:<10}  failed: {r['error'][:60]}")
            continue
        lines.append(f"{r['scene']:<10}{r['engine']:<10}{r['budget']:>7}{r['wall_s']:>9.2f}"
                     f"{r['wall_excl_compile_s']:>9.2f}{r['max_mean_err_sd']:>14.3g}"
                     f"{r['max_sd_rel_err']:>12.3g}  {r['worst_mean']} / {r['worst_sd']}")
    return "\n".join(lines)


_COLOURS = {"nuts": "C0", "nutpie": "C4", "laplace": "C1", "advi": "C2", "advi_cold": "C8",
            "grid": "C3",
            "curve_fit": "k"}


def plot_error_vs_time(rows, path):
    """Two rows of panels (mean error, sd error) against wall time, one column per scene."""
    # matplotlib here: the Agg backend is chosen before pyplot is imported
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # after use("Agg"), as above

    scenes = list(dict.fromkeys(r["scene"] for r in rows))
    fig, axes = plt.subplots(2, len(scenes), figsize=(3.4 * len(scenes), 6.4), squeeze=False)
    floor = 1e-4
    for j, scene in enumerate(scenes):
        for i, (key, label) in enumerate((
                ("max_mean_err_sd", "max |mean − ref| [ref sd]"),
                ("max_sd_rel_err", "max |sd/ref sd − 1| [-]"))):
            ax = axes[i, j]
            for engine in dict.fromkeys(r["engine"] for r in rows if r["scene"] == scene):
                sel = [r for r in rows if r["scene"] == scene and r["engine"] == engine]
                y = [max(r[key], floor) for r in sel]
                colour = _COLOURS.get(engine, "C5")
                marker = "*" if engine == "curve_fit" else "o"
                ax.plot([r["wall_s"] for r in sel], y, marker=marker, color=colour,
                        label=engine, ms=8 if marker == "*" else 5)
                excl = [(r["wall_excl_compile_s"], v) for r, v in zip(sel, y, strict=True)
                        if r["wall_excl_compile_s"] > 0]  # NaN or ~0: nothing to plot
                if engine != "curve_fit" and excl:
                    ax.plot(*zip(*excl, strict=True), marker="o", mfc="none", ls=":",
                            color=colour)
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.grid(True, which="major", alpha=0.3)
            if i == 0:
                ax.set_title(f"{scene} (ref: {sel[0]['reference']})", fontsize=9)
            if j == 0:
                ax.set_ylabel(label)
    axes[0, 0].legend(fontsize=8, loc="best")
    fig.suptitle("Engine error against wall time (bundled simulated data)")
    fig.supxlabel("wall time [s]  (filled: compilation included, open: excluded)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ---------------------------------------------------------------------------
# the plain PyMC script and the command timings
# ---------------------------------------------------------------------------


def plain_pymc_script(csv_path, seed=None) -> str:
    """Source of the PyMC script a user would write for the default column dataset.

    One ``pm.Model`` with the same priors and likelihood as ``janssen fit``
    (log F ~ Normal(log W·exprel(ε·2KµH/R), σ)), sampled with ``pm.sample()``
    at its defaults (2 chains, 1000 draws, 1000 tuning steps, one process per
    chain) with PyMC's own NUTS named (``nuts_sampler="pymc"``: PyMC 6.5 would
    otherwise switch to nutpie where it is installed), then ``az.summary``. No
    janssen import. ``seed`` (None: unseeded, as a user would run it) makes a run
    reproducible; the benchmark varies it, since the (K, µ) ridge makes this script's
    run time depend strongly on the seed.
    """
    return f'''"""Plain PyMC fit of the Janssen column (what a user would write)."""
import arviz as az
import numpy as np
import pandas as pd
import pymc as pm
import pytensor.tensor as pt

df = pd.read_csv({str(csv_path)!r})
H = df["height_mm"].to_numpy() * 1e-3
eps = df["direction"].to_numpy()
R = 0.018
W = 0.625 * 7800 * 9.81 * np.pi * R**2 * H
with pm.Model():
    K = pm.TruncatedNormal("K", mu=1.08, sigma=0.05, lower=0)
    mu = pm.TruncatedNormal("mu_d_ref", mu=0.15, sigma=0.1, lower=0)
    sigma = pm.HalfNormal("sigma_column", sigma=0.05)
    z = eps * 2 * K * mu * H / R
    pm.Normal("obs", mu=pt.log(W * pt.expm1(z) / z), sigma=sigma,
              observed=np.log(df["force_N"].to_numpy()))
    idata = pm.sample(draws=1000, chains=2, random_seed={seed!r}, nuts_sampler="pymc")
print(az.summary(idata))
'''


def _janssen_cmd():
    return [sys.executable, "-m", "janssen.inference.cli"]


def _timed(cmd, **kw):
    """Wall time of ``cmd`` as a subprocess, and the process."""
    start = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, **kw)
    return time.perf_counter() - start, proc


def _timed_cpu(cmd, **kw):
    """``(wall s, CPU s, process)``: CPU is user + system of the child and its children,
    the figure that a machine loaded by other jobs distorts least."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    wall, proc = _timed(cmd, **kw)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, proc


def _plain_min_ess(stdout):
    """Smallest ``ess_bulk`` of the ``az.summary`` table the plain script prints."""
    lines = [line.split() for line in stdout.splitlines() if line.strip()]
    # PyMC's progress bar comes first on stdout: the table starts at its header.
    heads = [i for i, words in enumerate(lines) if "ess_bulk" in words]
    if not heads:
        return float("nan")
    col = lines[heads[-1]].index("ess_bulk") + 1  # data rows start with the variable's name
    values = []
    for words in lines[heads[-1] + 1:]:
        try:
            values.append(float(words[col]))
        except (IndexError, ValueError):
            break
    return min(values) if values else float("nan")


#: The issue-16 table: work → target wall time [s] (a ratio for the plain-PyMC pair).
SPEED_TARGETS = {"fit_default_vs_plain_pymc": 0.4, "fit_stickslip": 2.0,
                 "sbc_column_60": 15.0, "sbc_stickslip_100_workers_2": 60.0}


def _median(values):
    finite = [v for v in values if math.isfinite(v)]
    return float(np.median(finite)) if finite else float("nan")


def _load():
    """The 1-minute load average (None where the platform has none)."""
    try:
        return round(os.getloadavg()[0], 2)
    except OSError:
        return None


def _command_row(name, cmd, *, ess=None):
    """An empty row of :func:`speed_table` for ``cmd`` (runs are added by :func:`_run_into`)."""
    row = {"work": name, "command": " ".join(cmd[2:]), "cmd": cmd, "wall_s": [], "cpu_s": [],
           "load_avg": [], "target_s": SPEED_TARGETS.get(name)}
    if ess is not None:
        row["min_ess_bulk"], row["ess"] = [], ess
    return row


def _run_into(row):
    """One run of ``row``'s command: its wall and CPU seconds, the load before it."""
    row["load_avg"].append(_load())
    wall, cpu, proc = _timed_cpu(row["cmd"])
    ok = proc.returncode == 0
    row["wall_s"].append(wall if ok else float("nan"))
    row["cpu_s"].append(cpu if ok else float("nan"))
    if ok and "ess" in row:
        row["min_ess_bulk"].append(row["ess"](proc.stdout))


def _plain_pair(tmp, seed, pair):
    """One pair of the plain-PyMC comparison: the script, then ours, same seed."""
    nan = float("nan")
    script = Path(tmp) / f"plain_fit_{seed}.py"
    script.write_text(plain_pymc_script(data_path("column_height_16um.csv"), seed=seed))
    load = _load()
    p_wall, p_cpu, proc = _timed_cpu([sys.executable, str(script)])
    if proc.returncode != 0:
        p_wall = p_cpu = nan
    plain_ess = _plain_min_ess(proc.stdout) if proc.returncode == 0 else nan
    o_wall, o_cpu, proc = _timed_cpu(_janssen_cmd() + ["fit", "--json", "--seed", str(seed)])
    if proc.returncode != 0:
        o_wall = o_cpu = nan
    ours_ess = (json.loads(proc.stdout)["diagnostics"]["min_ess_bulk"]
                if proc.returncode == 0 else nan)
    pair["pairs"].append({"seed": seed, "ours_s": o_wall, "plain_s": p_wall,
                          "ours_cpu_s": o_cpu, "plain_cpu_s": p_cpu,
                          "ours_min_ess_bulk": ours_ess, "plain_min_ess_bulk": plain_ess,
                          "load_avg": load})


def speed_table(*, repeats=3, sbc=True, stickslip_sbc=True, sbc_repeats=None) -> list:
    """The rows of issue 16's speed table, measured in this run, interleaved.

    Row 1 is ``janssen fit --json`` of the default dataset against the plain
    PyMC script (:func:`plain_pymc_script`) on the same file, pair by pair:
    each pair runs the script, then our command, with the same seed;
    ``ratio`` is the median of our wall times over the median of the
    script's, ``ratio_cpu`` the same for CPU, and both report their smallest
    bulk ESS. The other rows time ``janssen fit data/stickslip.csv``,
    ``janssen sbc column --sims 60`` and (``stickslip_sbc``) ``janssen sbc
    stickslip --sims 100 --workers 2``. The runs are interleaved: round ``r``
    runs pair ``r``, then one run of each other row (SBC rows in the first
    ``sbc_repeats`` rounds, by default all), so that a change of the machine's
    load falls on every row alike; each run records the 1-minute load average
    before it (``load_avg``). Medians over the runs; nothing is asserted: the
    figures depend on the machine and its load.
    """
    sbc_repeats = repeats if sbc_repeats is None else sbc_repeats
    pair = {"work": "fit_default_vs_plain_pymc", "pairs": [],
            "target_ratio": SPEED_TARGETS["fit_default_vs_plain_pymc"]}
    fit = _command_row("fit_stickslip", _janssen_cmd() + [
        "fit", str(data_path("stickslip.csv")), "--json"],
        ess=lambda out: json.loads(out)["diagnostics"]["min_ess_bulk"])
    sbc_rows = []
    if sbc:
        sbc_rows.append(_command_row("sbc_column_60", _janssen_cmd() + [
            "sbc", "column", "--sims", "60", "--json"]))
    if sbc and stickslip_sbc:
        sbc_rows.append(_command_row("sbc_stickslip_100_workers_2", _janssen_cmd() + [
            "sbc", "stickslip", "--sims", "100", "--workers", "2", "--json"]))
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(repeats):
            _plain_pair(tmp, r + 1, pair)
            _run_into(fit)
            for row in sbc_rows if r < sbc_repeats else ():
                _run_into(row)
    for key in ("ours_s", "plain_s", "ours_cpu_s", "plain_cpu_s"):
        pair[f"median_{key}"] = _median([p[key] for p in pair["pairs"]])
    pair["ratio"] = pair["median_ours_s"] / pair["median_plain_s"]
    pair["ratio_cpu"] = pair["median_ours_cpu_s"] / pair["median_plain_cpu_s"]
    rows = [pair]
    for row in [fit, *sbc_rows]:
        row.pop("cmd"), row.pop("ess", None)
        row["median_wall_s"], row["median_cpu_s"] = _median(row["wall_s"]), _median(row["cpu_s"])
        rows.append(row)
    return rows


def format_speed(rows) -> str:
    """The speed table as text: work, medians (wall, CPU), target."""
    lines = [f"{'work':<30}{'median wall':>13}{'median CPU':>12}{'target':>10}  notes"]
    for r in rows:
        if "pairs" in r:
            ess = [p["ours_min_ess_bulk"] for p in r["pairs"]]
            plain_ess = [p["plain_min_ess_bulk"] for p in r["pairs"]]
            lines.append(f"{'fit default / plain PyMC':<30}{r['ratio']:>12.2f}x"
                         f"{r['ratio_cpu']:>11.2f}x{r['target_ratio']:>9.2f}x  "
                         f"ours {r['median_ours_s']:.2f} s, plain {r['median_plain_s']:.2f} s; "
                         f"min ESS ours {min(ess):.0f}, plain {min(plain_ess):.0f}; load "
                         f"{min(p['load_avg'] or 0 for p in r['pairs']):.1f}-"
                         f"{max(p['load_avg'] or 0 for p in r['pairs']):.1f}")
            continue
        notes = [f"{len(r['wall_s'])} run(s)"]
        notes += [f"min ESS {min(r['min_ess_bulk']):.0f}"] if r.get("min_ess_bulk") else []
        loads = [x for x in r.get("load_avg", []) if x is not None]
        notes += [f"load {min(loads):.1f}-{max(loads):.1f}"] if loads else []
        lines.append(f"{r['work']:<30}{r['median_wall_s']:>12.1f}s{r['median_cpu_s']:>11.1f}s"
                     f"{r['target_s']:>9.1f}s  {', '.join(notes)}")
    return "\n".join(lines)


def time_commands(*, repeats=3, stickslip=True, sbc=True) -> dict:
    """Wall times of the commands a user runs, as subprocesses in this run.

    ``speed``: :func:`speed_table` (the issue-16 table; SBC rows if ``sbc``,
    stick-slip rows if ``stickslip``). Also ``janssen --help``, ``janssen
    check`` and (if ``stickslip``) the whole ``janssen gap`` (:func:`gap_speed`).
    """
    out = {"speed": speed_table(repeats=repeats, sbc=sbc, stickslip_sbc=stickslip)}
    pair = out["speed"][0]
    out["fit_default_s"] = [p["ours_s"] for p in pair["pairs"]]
    out["plain_pymc_s"] = [p["plain_s"] for p in pair["pairs"]]
    out["fit_min_ess_bulk"] = [p["ours_min_ess_bulk"] for p in pair["pairs"]]
    out["speedup_median"] = 1.0 / pair["ratio"]
    out["help_s"] = min(_timed(_janssen_cmd() + ["--help"])[0] for _ in range(3))
    out["check_s"] = min(_timed(_janssen_cmd() + ["check", str(data_path("stickslip.csv"))])[0]
                         for _ in range(3))
    if stickslip:
        out.update(gap_speed(repeats=repeats))
    return out


def gap_speed(repeats=3) -> dict:
    """Wall and CPU time of the whole ``janssen gap`` of the four bundled files
    (:func:`janssen.inference.gap.timing.time_gap`: fresh processes, medians,
    run_gap's phases). Measured, never asserted: the figure depends on the load."""
    return time_gap(repeats=repeats, echo=None)


# ---------------------------------------------------------------------------
# the whole benchmark
# ---------------------------------------------------------------------------


def _engines_available():
    try:
        import nutpie  # noqa: F401  (an optional extra: its absence is the answer)
        return True
    except ImportError:
        return False


def run_benchmark(*, quick=False, scenes=None, seed=1, log=print) -> tuple[list, list]:
    """Every scene × engine × budget; returns (summary rows, parameter rows)."""
    budgets = dict(QUICK_BUDGETS if quick else BUDGETS)
    if not _engines_available():
        budgets.pop("nutpie", None)
    rows, prows = [], []
    for scene in scenes or BENCHMARK_SCENES:
        files = BENCHMARK_SCENES[scene]
        reference, label, ref_s = reference_posterior(files, quick=quick, seed=seed)
        log(f"[{scene}] reference {label} in {ref_s:.1f} s")
        _, spec = _build(files)
        d = sum(int(np.size(v)) for v in spec.model.initial_point().values())
        for engine, engine_budgets in budgets.items():
            if engine == "grid" and d > GRID_MAX_DIM:
                continue
            # Fixed cost (compile, set-up): a run at the smallest budget; --quick skips
            # it and subtracts the engine's own compile time where it reports one.
            try:
                fixed = None if quick else _run(files, engine, PROBE[engine], seed)[1]
            except Exception as err:  # an engine that fails on a scene is a result too
                log(f"[{scene}] {engine}: failed: {type(err).__name__}: {err}")
                rows.append({**_row(scene, engine, 0, math.nan, math.nan, 0, [], label),
                             "error": f"{type(err).__name__}: {err}"[:200]})
                continue
            for budget in engine_budgets:
                try:
                    moments, wall, div, timing = _run(files, engine, budget, seed)
                except Exception as err:
                    log(f"[{scene}] {engine} {budget}: failed: {type(err).__name__}: {err}")
                    rows.append({**_row(scene, engine, budget, math.nan, math.nan, 0, [],
                                        label), "error": f"{type(err).__name__}: {err}"[:200]})
                    continue
                base = fixed if fixed is not None else timing.get("compile_s", float("nan"))
                scored = _score(moments, reference)
                rows.append(_row(scene, engine, budget, wall, max(wall - base, 0.0), div,
                                 scored, label))
                prows += [{"scene": scene, "engine": engine, "budget": budget, **r}
                          for r in scored]
                log(f"[{scene}] {engine} {budget}: {wall:.2f} s, "
                    f"mean err {rows[-1]['max_mean_err_sd']:.3g} sd")
        cf, wall = curve_fit_baseline(files)
        scored = _score(cf, reference)
        rows.append(_row(scene, "curve_fit", 0, wall, wall, 0, scored, label))
        prows += [{"scene": scene, "engine": "curve_fit", "budget": 0, **r} for r in scored]
    return rows, prows


def _row(scene, engine, budget, wall, excl, div, scored, label):
    m, wm = _worst(scored, "mean_err_sd")
    s, ws = _worst(scored, "sd_rel_err")
    return {"scene": scene, "engine": engine, "budget": budget, "wall_s": wall,
            "wall_excl_compile_s": excl, "max_mean_err_sd": m, "worst_mean": wm,
            "max_sd_rel_err": s, "worst_sd": ws, "divergences": div, "reference": label}


def write_benchmark(out, *, quick=False, log=None) -> str:
    """Run the benchmark and write its folder whole (``janssen benchmark``).

    Parameters
    ----------
    out : str or Path
        The output folder (benchmark.csv, benchmark_parameters.csv,
        stability.csv, speed.json, error_vs_time.png), committed atomically.
    quick : bool
        Tiny budgets (for CI); the speed section only with ``JANSSEN_BENCH_SPEED``.
    log : callable, optional
        Receives progress lines.

    Returns
    -------
    str
        The tables a person reads.
    """
    quick = bool(quick)
    rows, prows = run_benchmark(quick=quick, log=log or (lambda s: None))
    stability = run_stability(quick=quick)
    speed = time_commands(repeats=1 if quick else 3, stickslip=not quick, sbc=not quick) \
        if not quick or os.environ.get("JANSSEN_BENCH_SPEED") else {}
    with atomic_directory(out) as tmp:
        pd.DataFrame(rows).to_csv(tmp / "benchmark.csv", index=False)
        pd.DataFrame(prows).to_csv(tmp / "benchmark_parameters.csv", index=False)
        pd.DataFrame(stability).to_csv(tmp / "stability.csv", index=False)
        (tmp / "speed.json").write_text(json.dumps(speed, indent=2) + "\n")
        plot_error_vs_time(rows, tmp / "error_vs_time.png")
    lines = [format_benchmark(rows), "", format_stability(stability)]
    if speed:
        lines += ["", format_speed(speed["speed"]),
                  f"janssen --help {speed['help_s']:.2f} s, janssen check {speed['check_s']:.2f} s"]
        if "gap_s" in speed:
            lines.append(f"janssen gap (4 bundled files, sensitivity included): "
                         f"{speed['gap_s']:.1f} s wall, {speed['gap_cpu_s']:.1f} s CPU "
                         "(target 20 s)")
    return "\n".join(lines)
