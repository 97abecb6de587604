"""Stability report: the cases that break naive code, fitted end to end.

Each case simulates a dataset from the forward models (:mod:`janssen.models`)
at a known truth, in a regime where a naive implementation fails, fits it
with the default engine and reports

- divergences, worst R-hat, smallest bulk ESS;
- NaN / ±inf counts of ``logp`` and of its gradient, over posterior draws and
  over a wide cloud (the Laplace mode ± :data:`CLOUD_SDS` sds, where a sampler
  wanders during warm-up);
- whether the truth is recovered: ``max |mean − truth| / sd`` over the
  parameters the data identify, below :data:`Z_MAX`.

=====================  ==========================================================
``tall_column``        H/R from 0.06 to 50, ε = ±1: ``x`` up to 14, forces up
                       to 10⁶ W (the naive ``expm1(x)/x`` is fine here, its log
                       overflows only for x > 709; included for the sampler)
``near_zero_friction`` K·µ = 10⁻⁴: ``x`` ~ 10⁻⁴, the closed form cancels
``saturation``         ε = −1 only, H up to 50 R: F ≈ ρgπR²λ, the data pin λ
``five_decades``       V from 10⁻³ to 10² µm/s with b
``stick_0p1_to_1e5``   stick times from ~0.1 s to 1.6·10⁵ s and steady rows
``transition``         velocities within 0.3 %–30 % of V_c on both sides (the
                       two roots merge; steady rows enter through max g)
``ridge``              column data alone identify only p = K·µ: sampled as
                       (K, p), K follows its prior; beside it the naive (K, µ)
                       model of :func:`naive_ridge_model` under plain
                       ``pm.sample()`` (diagonal mass matrix, default tuning)
``tiny_sd``            0.001 % noise: posterior sds ~10⁻⁶ of the means
=====================  ==========================================================

A case that fails is reparameterised in the model (the K·µ products, the
log-space noise) or kept failing in ``tests/inference/validation/test_stability.py`` as
``xfail(reason=...)``.
"""

import math
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pymc as pm
from janssen.models.constants import PAPER
from janssen.models.janssen import janssen_force, log_janssen_force
from janssen.models.scenes import build_model
from janssen.models.stick import Regime, solve_peak_gap, solve_stick_time, strength

from ..engines import laplace_approximation, run_engine
from ..loading import Dataset
from ..summary import summarize
from ..unconstrained import (
    forward_transforms,
    logp_dlogp,
    ravel_point,
    to_unconstrained,
    value_layout,
)

__all__ = ["STABILITY_CASES", "QUICK_CASES", "BENCH_QUICK_CASES", "make_case", "run_case",
           "run_stability", "format_stability", "naive_ridge_model", "Z_MAX", "CLOUD_SDS"]

#: Truth counts as recovered when every identified parameter is within Z_MAX sds.
Z_MAX = 3.5
#: Half width of the cloud of points, in Laplace sds, where logp and dlogp are checked.
CLOUD_SDS = 10.0

STABILITY_CASES = ("tall_column", "near_zero_friction", "saturation", "five_decades",
         "stick_0p1_to_1e5", "transition", "ridge", "tiny_sd")
#: Cases cheap enough for ``--quick`` (no stick-time solver in the loop).
QUICK_CASES = ("tall_column", "near_zero_friction", "saturation", "five_decades", "ridge",
               "tiny_sd")

_K = 1.08


def _column_frame(rng, *, heights_m, p, directions=(1, -1), velocity=16.0, rh=42.0,
                  noise=0.005, b=0.0, velocities=None):
    rows = []
    for v in (velocities if velocities is not None else [velocity]):
        for eps in directions:
            for h in heights_m:
                kmu = p + _K * b * math.log10(v)
                f = float(janssen_force(h, p=kmu, direction=eps))
                rows.append({"height_mm": h * 1e3, "direction": eps, "velocity_um_s": v,
                             "rh_pct": rh, "force_N": f * math.exp(noise * rng.standard_normal())})
    return pd.DataFrame(rows)


def _stick_frame(rng, *, velocities, force_min, p_s0, q_s, height_m=0.077, noise=0.01):
    # the model's scatter (models.scene_stickslip.column_stickslip): the strength S(t) e^ε,
    # then the root; S(t) e^ε = F_min + kVt has the roots of S(t) = e^−ε (F_min + kVt)
    shrink = np.exp(-noise * rng.standard_normal(len(velocities)))
    sol = solve_stick_time(velocity_um_s=velocities * shrink, force_min_N=force_min * shrink,
                           height_m=height_m, p_s0=p_s0, q_s=q_s)
    stick = sol.regime == Regime.STICK_SLIP
    fmax = np.where(stick, force_min + PAPER.stiffness_N_m * velocities * 1e-6 * sol.t_stick_s,
                    np.nan)
    return pd.DataFrame({"velocity_um_s": velocities, "force_min_N": force_min,
                         "height_mm": height_m * 1e3, "rh_pct": 45.0, "force_max_N": fmax,
                         "regime": np.where(stick, "stick-slip", "steady")}), sol


def _transition_velocity(*, force_min, p_s0, q_s, height_m=0.077):
    """``V_c`` where ``max g = 0``, by bisection in log V [µm/s]."""
    lo, hi = -4.0, 4.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        _, gap = solve_peak_gap(velocity_um_s=10**mid, force_min_N=force_min,
                                height_m=height_m, p_s0=p_s0, q_s=q_s)
        lo, hi = (mid, hi) if gap > 0 else (lo, mid)
    return 10 ** (0.5 * (lo + hi))


def make_case(name, seed=0):
    """``(frame, truth, what)`` of a case: the simulated data and the true parameters."""
    rng = np.random.default_rng([seed, STABILITY_CASES.index(name)])
    R = 0.018
    if name == "tall_column":
        heights = R * np.geomspace(0.06, 50, 16)
        return (_column_frame(rng, heights_m=heights, p=0.1404), {"p": 0.1404},
                "H/R 0.06–50, ε = ±1")
    if name == "near_zero_friction":
        heights = np.arange(10, 160, 10) * 1e-3
        return (_column_frame(rng, heights_m=heights, p=1e-4), {"p": 1e-4},
                "K·µ = 1e-4 (x ~ 1e-4)")
    if name == "saturation":
        heights = R * np.geomspace(1, 50, 15)
        return (_column_frame(rng, heights_m=heights, p=0.1836, directions=(-1,)),
                {"p": 0.1836}, "ε = −1, H/R 1–50 (saturated)")
    if name == "five_decades":
        return (_column_frame(rng, heights_m=[0.077], p=0.11, directions=(1,), b=0.012,
                              velocities=np.repeat(np.logspace(-3, 2, 11), 2)),
                {"p": 0.11, "b": 0.012}, "V 1e-3–1e2 µm/s")
    if name == "stick_0p1_to_1e5":
        p_s0, q_s = 0.135, 0.0194
        fmin = float(strength(0.01, height_m=0.077, p_s0=p_s0, q_s=q_s))
        # the fastest stick-slip row at 158 µm/s sticks with probability 0.93 under the 1 %
        # strength scatter (at 200 µm/s, 0.69: its regime is drawn, see column_stickslip)
        v = np.concatenate([np.logspace(-3, 2.2, 12), [1000.0, 2000.0]])
        frame, sol = _stick_frame(rng, velocities=v, force_min=fmin, p_s0=p_s0, q_s=q_s)
        t = sol.t_stick_s[np.isfinite(sol.t_stick_s)]
        return (frame, {"p_s0": p_s0, "beta_s": q_s / _K},
                f"t_stick {t.min():.2g}–{t.max():.2g} s")
    if name == "transition":
        p_s0, q_s, fmin = 0.135, 0.0194, 6.6
        vc = _transition_velocity(force_min=fmin, p_s0=p_s0, q_s=q_s)
        rel = np.array([0.3, 0.1, 0.03, 0.01, 0.003])
        v = np.concatenate([vc * (1 - rel), vc * (1 + rel), vc * np.array([0.01, 0.001])])
        frame, _ = _stick_frame(rng, velocities=np.sort(v), force_min=fmin, p_s0=p_s0,
                                q_s=q_s)
        return (frame, {"p_s0": p_s0, "beta_s": q_s / _K},
                f"V within 0.3–30 % of V_c = {vc:.3g} µm/s")
    if name == "ridge":
        heights = np.arange(10, 160, 10) * 1e-3
        return (_column_frame(rng, heights_m=heights, p=0.1404), {"p": 0.1404, "K": _K},
                "only K·µ identified; K from its prior")
    if name == "tiny_sd":
        heights = np.arange(10, 160, 10) * 1e-3
        return (_column_frame(rng, heights_m=heights, p=0.1404, noise=1e-5),
                {"p": 0.1404}, "noise 1e-5: sd/mean ~ 1e-6")
    raise ValueError(f"unknown stability case {name!r}; known: {', '.join(STABILITY_CASES)}")


def _datasets(frame):
    """The case's frame as a Dataset, bypassing the loader's plausibility rules
    (a 50 R column pushed up carries 10⁶ N: absurd in the lab, a fair test of
    the numerics)."""
    kind = "stickslip" if "force_max_N" in frame else "column"
    return [Dataset(path=Path(f"<stability:{kind}>"), scene=kind, kind=kind, frame=frame,
                    rows=np.arange(2, len(frame) + 2))]


def _nonfinite(model, tree, lap, rng, n=200):
    """NaN and inf counts of logp and its gradient at posterior draws and over a cloud."""
    fn = logp_dlogp(model)
    layout = value_layout(model)
    post = tree["posterior"]
    # Posterior draws, mapped back to the value variables' unconstrained space.
    forward = forward_transforms(model)
    chains, draws = post.sizes["chain"], post.sizes["draw"]
    pick = rng.integers(0, chains * draws, size=n)
    points = []
    for i in pick:
        c, d = divmod(int(i), draws)
        values = {rv: np.asarray(post[rv].values[c, d]) for rv in forward}
        points.append(ravel_point(to_unconstrained(forward, values), layout))
    d = len(lap.mode)
    cloud = lap.mode + CLOUD_SDS * lap.sd * rng.uniform(-1, 1, size=(n, d))
    counts = {"nan_logp": 0, "inf_logp": 0, "nan_grad": 0, "inf_grad": 0}
    with np.errstate(all="ignore"):
        for x in [*points, *cloud]:
            lp, g = fn(np.asarray(x, float))
            counts["nan_logp"] += int(np.isnan(lp))
            counts["inf_logp"] += int(np.isinf(lp))
            counts["nan_grad"] += int(np.isnan(g).any())
            counts["inf_grad"] += int(np.isinf(g).any())
    return counts


def naive_ridge_model(frame):
    """The column model as a user would write it: ``(K, µ)`` sampled directly.

    Only ``K·µ`` enters the force, so the posterior is a thin curved ridge in
    ``(K, µ)``; the toolkit samples ``(K, p = K·µ)`` instead (see
    :mod:`janssen.models.scenes`).
    """
    h = frame["height_mm"].to_numpy() * 1e-3
    with pm.Model() as model:
        K = pm.TruncatedNormal("K", mu=1.08, sigma=0.05, lower=0)
        mu = pm.TruncatedNormal("mu_d_ref", mu=0.15, sigma=0.1, lower=0)
        sigma = pm.HalfNormal("sigma_column", sigma=0.05)
        pm.Deterministic("p", K * mu)
        pm.Normal("obs", mu=log_janssen_force(h, p=K * mu,
                                              direction=frame["direction"].to_numpy()),
                  sigma=sigma, observed=np.log(frame["force_N"].to_numpy()))
    return model


def run_case(name, *, draws=500, chains=2, seed=0, naive=False) -> dict:
    """Fit one case with NUTS and report its diagnostics (one row of the report)."""
    frame, truth, what = make_case(name, seed)
    start = time.perf_counter()
    spec = build_model(_datasets(frame))
    if naive:
        model, params, initvals = naive_ridge_model(frame), ["K", "mu_d_ref", "p"], None
        name = f"{name}_naive"
    else:
        model, params = spec.model, spec.parameters
        initvals = spec.chain_initvals(chains, seed)
    if naive:  # what a user's plain pm.sample() gives on the (K, µ) ridge
        # PyMC's own NUTS, named: PyMC 6.5 switches pm.sample to nutpie where installed
        tree = pm.sample(draws=draws, chains=chains, cores=1, random_seed=seed, model=model,
                         nuts_sampler="pymc", progressbar=False,
                         compute_convergence_checks=False)
        timing = {"cores": 1}
    else:
        tree, timing = run_engine(model, engine="nuts", draws=draws, chains=chains,
                                  seed=seed, initvals=initvals)
    summary = summarize(tree, params)
    rng = np.random.default_rng(seed)
    lap = laplace_approximation(model, initvals=(initvals or [{}])[0])
    counts = _nonfinite(model, tree, lap, rng)
    z = {k: abs(summary[k]["mean"] - v) / summary[k]["sd"] for k, v in truth.items()
         if k in summary and summary[k]["sd"]}
    divergences = int(np.asarray(tree["sample_stats"]["diverging"]).sum())
    r_hat = max(s["r_hat"] for s in summary.values())
    ess = min(s["ess_bulk"] for s in summary.values())
    worst = max(z, key=z.get) if z else ""
    rel_sd = {k: summary[k]["sd"] / abs(summary[k]["mean"]) for k in truth if k in summary}
    row = {"case": name, "what": what, "divergences": divergences, "max_r_hat": r_hat,
           "min_ess_bulk": ess, **counts, "max_z": max(z.values()) if z else float("nan"),
           "worst": worst, "min_sd_over_mean": min(rel_sd.values()) if rel_sd else float("nan"),
           "wall_s": time.perf_counter() - start, "cores": timing.get("cores")}
    row["truth_recovered"] = bool(z) and row["max_z"] < Z_MAX
    r_hat_max = 1.01 if draws >= 1000 else 1.03  # short quick runs: split R-hat is noisier
    row["ok"] = bool(divergences == 0 and r_hat < r_hat_max and ess >= 0.2 * chains * draws
                     and counts["nan_logp"] == 0 and counts["nan_grad"] == 0
                     and counts["inf_grad"] == 0 and row["truth_recovered"])
    return row


#: The benchmark's ``--quick`` report: one numerically stiff case and the tiny-sd one.
BENCH_QUICK_CASES = ("tall_column", "tiny_sd")


def run_stability(*, quick=False, seed=0) -> list:
    """Every case (:data:`BENCH_QUICK_CASES` with fewer draws when ``quick``), plus
    the naive (K, µ) ridge under plain ``pm.sample()``."""
    draws = 300 if quick else 1000
    rows = [run_case(name, draws=draws, seed=seed)
            for name in (BENCH_QUICK_CASES if quick else STABILITY_CASES)]
    rows.append(run_case("ridge", draws=draws, seed=seed, naive=True))
    return rows


def format_stability(rows) -> str:
    """The stability rows as an aligned text table."""
    head = (f"{'case':<20}{'div':>5}{'r_hat':>7}{'ess':>7}{'nan/inf lp':>11}"
            f"{'nan/inf grad':>13}{'max z':>7}{'sd/mean':>9}{'ok':>4}  what")
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(
            f"{r['case']:<20}{r['divergences']:>5}{r['max_r_hat']:>7.3f}"
            f"{r['min_ess_bulk']:>7.0f}{r['nan_logp']:>6}/{r['inf_logp']:<4}"
            f"{r['nan_grad']:>8}/{r['inf_grad']:<4}{r['max_z']:>7.2f}"
            f"{r['min_sd_over_mean']:>9.1e}{'yes' if r['ok'] else 'NO':>4}  {r['what']}")
    return "\n".join(lines)
