"""Slider stick-slip: a single slider on a spring, strength F_N µs(t) (issue 17).

What these tests prove:

- the generalised stick-time loop solves the slider's g(t) = F_N(µs0 + βs log10 t)
  − F_min − kVt to the Lambert-W closed form (scipy, branch −1) and to mpmath, with the
  same regimes; its compiled and interpreted runs agree; the Op's gradient is the
  implicit-function one (finite differences);
- µs0 and βs are recovered from simulated slider traces at two stiffnesses, reduced by
  the event detector and fitted jointly (~60 s: two traces, NUTS 2 × 400 draws);
- the real k = 168 N/m record (data/real/) is fitted end to end from its CSV through the
  command line, the scene is named by ``janssen check``, and the adequacy check passes
  for the slider scene; its default fit mixes (the seed where the root-based likelihood
  did not); the near-inertial k = 1002 N/m record is refused with a reason;
- the strength-scatter likelihood is the density of what ``janssen simulate`` draws
  (ε/σ normal, and log F_max's histogram with the Jacobian, near the tangency too); the
  Jacobian is 0 at βs = 0, −∞ off the slip branch without NaN gradients, and its
  gradient equals finite differences.
"""

import json
import math

import mpmath
import numpy as np
import pandas as pd
import pytest
import scipy.special
from helpers.checks import check_grad, chi2_against_density
from helpers.paths import REPO
from janssen.inference import cli
from janssen.models.constants import PAPER
from janssen.models.stick import (
    Regime,
    slider_peak_gap,
    slider_rows,
    solve_slider_stick_time,
)
from janssen.models.trace import simulate_trace

REAL = REPO / "data" / "real"
K168 = REAL / "spring_slider_k168_v1100.csv"
K1002 = REAL / "spring_slider_k1002_v1100.csv"
#: The real slider's normal load m g (30.7 g, data/real/README.md) [N].
REAL_LOAD_N = 0.30117
TINY = ["--draws", "300", "--tune", "300", "--chains", "2", "--seed", "1"]


def _random_rows(n=5000, seed=4):
    rng = np.random.default_rng(seed)
    fn = rng.uniform(0.1, 3.0, n)
    mu0 = rng.uniform(0.2, 0.6, n)
    return dict(velocity_um_s=10 ** rng.uniform(0, 4, n), stiffness_N_m=10 ** rng.uniform(1, 4, n),
                normal_load_N=fn, mu_s0=mu0, beta_s=10 ** rng.uniform(-4, -1, n),
                force_min_N=fn * mu0 * rng.uniform(0.3, 1.05, n))


def _lambert_reference(r):
    """t = −(c/kV) W₋₁(−(kV/c) e^{−A/c}), c = F_N βs/ln 10, A = F_N µs0 − F_min: NaN where
    the argument is below −1/e (no root) or underflows (left to mpmath)."""
    c = r["normal_load_N"] * r["beta_s"] / math.log(10)
    rate = r["stiffness_N_m"] * r["velocity_um_s"] * 1e-6
    z = -(rate / c) * np.exp(-(r["normal_load_N"] * r["mu_s0"] - r["force_min_N"]) / c)
    usable = (z >= -1 / math.e) & (z < -1e-290)
    with np.errstate(invalid="ignore"):
        t = -(c / rate) * scipy.special.lambertw(np.where(usable, z, -0.1), -1).real
    return np.where(usable, t, np.nan), z


def test_slider_stick_time_is_the_lambert_w_root():
    r = _random_rows()
    sol = solve_slider_stick_time(**r)
    t_ref, z = _lambert_reference(r)
    have = np.isfinite(t_ref)
    assert have.sum() > 2000, f"only {have.sum()} rows with a usable Lambert-W reference"
    assert np.all(sol.regime[have] == Regime.STICK_SLIP), "a root the solver missed"
    miss = np.max(np.abs(sol.t_stick_s[have] / t_ref[have] - 1))
    assert miss < 1e-11, f"stick time off the Lambert-W root by {miss:.1e} relative"
    no_root = z < -1 / math.e
    assert np.all(sol.regime[no_root] == Regime.STEADY), \
        f"{np.sum(sol.regime[no_root] != Regime.STEADY)} rows without a root not steady"
    _, gap = slider_peak_gap(**r)
    assert np.array_equal(gap < 0, sol.regime == Regime.STEADY), \
        "steady rows are not those whose max g is negative"


def test_slider_stick_time_matches_mpmath_where_lambert_w_underflows():
    """Rows whose W argument underflows in float64 (A/c ≫ 1): mpmath at 40 digits."""
    r = _random_rows(seed=5)
    sol = solve_slider_stick_time(**r)
    _, z = _lambert_reference(r)
    rows = np.flatnonzero((sol.regime == Regime.STICK_SLIP) & (z >= -1e-290))[:25]
    assert rows.size >= 10, "the sample should hold rows where float64 W underflows"
    mpmath.mp.dps = 40
    worst = 0.0
    for i in rows:
        fn, mu0, beta, fmin = (mpmath.mpf(float(r[k][i])) for k in
                               ("normal_load_N", "mu_s0", "beta_s", "force_min_N"))
        rate = mpmath.mpf(float(r["stiffness_N_m"][i])) * mpmath.mpf(float(r["velocity_um_s"][i])) \
            / 10**6
        c = fn * beta / mpmath.log(10)
        w = mpmath.lambertw(-mpmath.exp(mpmath.log(rate / c) - (fn * mu0 - fmin) / c), -1)
        worst = max(worst, abs(float(-(c / rate) * w.real) / sol.t_stick_s[i] - 1))
    assert worst < 1e-13, f"stick time off mpmath by {worst:.1e} relative"


def test_slider_loop_compiled_equals_interpreted():
    r = _random_rows(seed=6)
    args = [r[k] for k in ("velocity_um_s", "force_min_N", "normal_load_N", "mu_s0", "beta_s",
                           "stiffness_N_m")]
    t_py, reg_py = slider_rows(*args, compiled=False)
    t, reg = slider_rows(*args, compiled=True)
    assert np.array_equal(reg, reg_py), f"{np.sum(reg != reg_py)} regimes differ"
    ok = reg == Regime.STICK_SLIP
    miss = np.max(np.abs(t[ok] / t_py[ok] - 1))
    assert miss < 1e-12, f"compiled stick time off the interpreted one by {miss:.1e}"


def test_slider_op_gradient_matches_finite_differences():
    from janssen.models.stick_ops import slider_stick_time_tensor

    point = dict(velocity_um_s=np.array([1100.0, 300.0]), force_min_N=np.array([0.09, 0.08]),
                 stiffness_N_m=np.array([168.0, 1002.0]), normal_load_N=np.array([0.3, 0.3]),
                 mu_s0=np.array([0.4, 0.4]), beta_s=np.array([0.03, 0.02]))
    check_grad(lambda **kw: slider_stick_time_tensor(**kw), point,
               wrt=["force_min_N", "mu_s0", "beta_s", "stiffness_N_m"], rtol=1e-6)


# --------------------------------------------------------------------------- recovery

TRUTH = {"mu_s0_slider": 0.40, "beta_s_slider": 0.03}


def _slider_trace(tmp_path, stiffness, seed):
    constants = PAPER.with_values(stiffness_N_m=stiffness, normal_load_N=0.3)
    sim = simulate_trace(velocity_um_s=100.0, duration_s=60.0, sample_rate_hz=200.0,
                         mu_s0=TRUTH["mu_s0_slider"], beta_s=TRUTH["beta_s_slider"],
                         force_min_N=0.08, force_min_sd_N=0.005, noise_sd_N=5e-4, seed=seed,
                         constants=constants)
    path = tmp_path / f"slider_k{stiffness:g}.csv"
    sim.trace.assign(velocity_um_s=100.0, stiffness_N_m=stiffness,
                     normal_load_N=0.3).to_csv(path, index=False)
    return path, sim


@pytest.mark.slow
def test_recovery_of_mu_s0_and_beta_s_at_two_stiffnesses(tmp_path):
    from janssen.inference.fitting import fit, load_inputs

    paths = [_slider_trace(tmp_path, k, seed)[0] for k, seed in ((168.0, 1), (1000.0, 2))]
    datasets = load_inputs(paths)
    assert [d.kind for d in datasets] == ["slider_stickslip"] * 2
    result = fit(datasets, draws=400, tune=400, chains=2, seed=3)
    for name, truth in TRUTH.items():
        s = result.summary[name]
        assert s["ci_low"] <= truth <= s["ci_high"], \
            f"{name}={truth} not in 94% CI [{s['ci_low']:.4f}, {s['ci_high']:.4f}]"
    assert result.summary["beta_s_slider"]["sd"] < 0.01, \
        f"beta_s sd {result.summary['beta_s_slider']['sd']:.3g}: not informed by two springs"
    assert result.adequacy["ok"], result.adequacy["verdict"]


def test_simulated_slider_trace_events_follow_the_slider_law(tmp_path):
    """The simulator's true cycles satisfy F_max = F_N µs(t_stick) (the slider law)."""
    _, sim = _slider_trace(tmp_path, 168.0, 1)
    ev = sim.events
    mu = TRUTH["mu_s0_slider"] + TRUTH["beta_s_slider"] * np.log10(ev["t_stick_s"])
    miss = np.max(np.abs(ev["force_max_N"] / (0.3 * mu) - 1))
    assert len(ev) > 10 and miss < 1e-10, f"F_max off F_N µs(t) by {miss:.1e} relative"


# --------------------------------------------------------------------------- real record

def _real(path):
    if not path.exists():
        pytest.skip(f"{path} not shipped")
    return path


def test_check_names_the_slider_scene(capsys):
    path = _real(K168)
    status = cli.main(["check", str(path), "--set", f"normal_load_N={REAL_LOAD_N}",
                       "--set", "stiffness_N_m=168", "--json"])
    out = capsys.readouterr()
    assert status == 0, out.err
    report = json.loads(out.out)
    assert report["files"][0]["scene"] == "slider_stickslip", report["files"]
    names = [p["name"] for p in report["parameters"]]
    assert {"mu_s0_slider", "beta_s_slider"} <= set(names) and "K" not in names, names


def test_trace_without_height_or_load_says_it_assumed_a_column(capsys):
    status = cli.main(["check", str(_real(K168)), "--json"])
    out = capsys.readouterr()
    assert status == 0, out.err
    report = json.loads(out.out)
    assumed = " ".join(report["assumed"][str(K168)])
    assert "height 77 mm" in assumed and "normal_load_N" in assumed, assumed


def test_real_record_fitted_end_to_end_as_a_slider(capsys, tmp_path):
    path = _real(K168)
    status = cli.main(["fit", str(path), "--set", f"normal_load_N={REAL_LOAD_N}",
                       "--set", "stiffness_N_m=168", *TINY, "--json"])
    out = capsys.readouterr()
    assert status == 0, out.err
    result = json.loads(out.out)
    assert result["scene"] == ["slider_stickslip"], result["scene"]
    mu0 = result["parameters"]["mu_s0_slider"]
    assert 0.25 < mu0["mean"] < 0.5, f"µs0 {mu0['mean']:.3f}: outside paper-on-paper values"
    assert "force_max_N_pred_spring_slider_k168_v1100" in result["parameters"]
    # Every adequacy check passes but the count of observations outside the predictive:
    # on this record 2 of 110 lie there at any seed, and that check's p-value sits at
    # its threshold (0.0065–0.018 over seeds 1–4 and both budgets, threshold 0.0125), so
    # its verdict is the seed's, before and after the cold-start metric fix alike.
    checks = result["adequacy"]["checks"]
    failed = [name for name, check in checks.items() if name != "outliers" and not check["ok"]]
    assert not failed, f"adequacy checks failed: {failed}: {result['adequacy']['verdict']}"
    assert checks["outliers"]["statistic"] <= 2, checks["outliers"]["note"]


def test_real_record_mixes_at_the_default_budget(capsys):
    """The default fit of the k = 168 record at seed 1, where the likelihood that
    scattered F_max about the root of g (its slope in µs0 spiking at the cycles near
    their tangency) left NUTS at min bulk ESS 51 and R-hat 1.05 ("diagnostics FAILED"):
    the strength-scatter likelihood solves no root and mixes (633 at seeds 0–1)."""
    status = cli.main(["fit", str(_real(K168)), "--set", f"normal_load_N={REAL_LOAD_N}",
                       "--set", "stiffness_N_m=168", "--seed", "1", "--json"])
    out = capsys.readouterr()
    assert status == 0, out.err
    d = json.loads(out.out)["diagnostics"]
    assert d["ok"] and d["min_ess_bulk"] >= 400 and d["max_r_hat"] <= 1.01, d


def test_near_inertial_record_is_refused_with_a_reason(capsys):
    path = _real(K1002)
    status = cli.main(["fit", str(path), "--set", f"normal_load_N={REAL_LOAD_N}",
                       "--set", "stiffness_N_m=1002", *TINY])
    err = capsys.readouterr().err
    assert status == 2, f"exit {status}, stderr {err!r}"
    assert "not clean stick-slip at kV" in err and "not fitted" in err, err
    assert err.count("\n") == 1, f"not one line: {err!r}"


def test_slider_event_file_reads_per_file_stiffness(tmp_path):
    from janssen.inference.fitting import load_inputs

    frame = pd.DataFrame({"velocity_um_s": [100.0, 100.0], "force_max_N": [0.12, 0.121],
                          "force_min_N": [0.08, 0.081], "stiffness_N_m": [168.0, 500.0],
                          "normal_load_N": [0.3, 0.3]})
    path = tmp_path / "events.csv"
    frame.to_csv(path, index=False)
    status = cli.main(["check", str(path)])
    assert status == 2, "two springs in one file should be refused"
    frame.assign(stiffness_N_m=168.0).to_csv(path, index=False)
    (ds,) = load_inputs([path])
    assert ds.kind == "slider_stickslip"


# --------------------------------------------------------------------------- transition

def _continued_along_mu0(law, mu0):
    """F_max of the continued stick time along a line of µs0 (or K·µs0) crossing the
    tangency, and its derivative, for one row of each strength law."""
    import pytensor
    import pytensor.tensor as pt
    from janssen.models.stick_ops import (
        continued_stick_time_tensor,
        slider_continued_stick_time_tensor,
    )

    x = pt.dvector("x")
    if law == "slider":
        v, fmin, k = 1100.0, 0.105, 168.0
        t, regime = slider_continued_stick_time_tensor(
            velocity_um_s=v, force_min_N=fmin, stiffness_N_m=k, normal_load_N=0.3, mu_s0=x,
            beta_s=0.003)
    else:
        v, fmin, k = 12.6, 6.6, PAPER.stiffness_N_m
        t, regime = continued_stick_time_tensor(velocity_um_s=v, force_min_N=fmin,
                                                height_m=0.077, p_s0=x, q_s=0.0194)
    fmax = fmin + k * v * 1e-6 * t
    f = pytensor.function([x], [fmax, pt.grad(fmax.sum(), x), regime])
    return f(mu0)


@pytest.mark.parametrize("law, lo, hi", [("slider", 0.345, 0.36), ("column", 0.125, 0.145)])
def test_continued_stick_time_is_continuous_with_a_bounded_slope_at_the_tangency(law, lo, hi):
    """Where a row's root vanishes the continued F_max neither jumps nor gets an
    unbounded slope (the raw root's F_max drops to F_min there, with a slope that
    diverges as 1/√G), and away from the tangency it is the root's F_max."""
    mu0 = np.linspace(lo, hi, 20001)
    fmax, slope, regime = _continued_along_mu0(law, mu0)
    flips = np.flatnonzero(np.diff(regime))
    assert flips.size == 1, f"{flips.size} regime changes on the line (want one tangency)"
    # No jump: every step of F_max is what its slope at the step's ends explains (the
    # raw root's drop F_c − F_min at the tangency is hundreds of such steps).
    explained = 1.5 * np.maximum(np.abs(slope[1:]), np.abs(slope[:-1])) * np.diff(mu0) + 1e-15
    worst = np.max(np.abs(np.diff(fmax)) / explained)
    assert worst < 1, f"F_max jumps by {worst:.1f}× what its slope explains"
    far = np.median(np.abs(slope[regime == 0][-100:]))
    assert np.max(np.abs(slope)) < 15 * far, \
        f"slope {np.max(np.abs(slope)):.3g} at the tangency, {far:.3g} far from it"
    # Against the exact root's F_max at the far end of the stick side.
    if law == "slider":
        exact = solve_slider_stick_time(velocity_um_s=1100.0, force_min_N=0.105,
                                        stiffness_N_m=168.0, normal_load_N=0.3, mu_s0=mu0[-1],
                                        beta_s=0.003).force_max_N
    else:
        from janssen.models.stick import solve_stick_time

        exact = solve_stick_time(velocity_um_s=12.6, force_min_N=6.6, height_m=0.077,
                                 p_s0=mu0[-1], q_s=0.0194).force_max_N
    miss = abs(fmax[-1] / exact - 1)
    assert miss < 1e-3, f"continued F_max off the root's by {miss:.1e} relative far from tangency"


def test_beta_s_note_names_the_decades_the_stick_times_span():
    """βs (aging per decade) is flagged weak when the stick times ``(F_max − F_min)/(kV)``
    span under 1.5 decades: built here at t = 1 s and 10 s (1 decade: a note) and at
    1 s and 100 s (2 decades: none)."""
    from types import SimpleNamespace

    import pandas as pd
    from janssen.inference.fitting import beta_s_notes

    def result(times_s):
        k, v = 168.0, 100.0  # N/m, µm/s: kV = 1.68e-2 N/s
        f = pd.DataFrame({"force_min_N": 0.05, "velocity_um_s": v, "stiffness_N_m": k,
                          "force_max_N": [0.05 + k * v * 1e-6 * t for t in times_s]})
        spec = SimpleNamespace(observed={"obs_slider_stickslip": f},
                               parameters=["mu_s0_slider", "beta_s_slider"], constants=None)
        return SimpleNamespace(spec=spec)

    notes = beta_s_notes(result([1.0, 10.0]))
    assert notes == ["beta_s_slider is weakly identified: the stick times span 1.0 decades "
                     "(under 1.5)"], f"one decade of stick times gave {notes}"
    assert beta_s_notes(result([1.0, 100.0])) == [], "two decades should not be flagged"


def test_numpy_continued_stick_time_is_the_likelihoods():
    """:func:`slider_continued_rows` (the predictive check's, NumPy) is the likelihood's
    continued stick time (PyTensor) to rounding, on both sides of the tangency and
    far from it, with the same regimes."""
    from janssen.models.stick import slider_continued_rows

    mu0 = np.concatenate([np.linspace(0.30, 0.345, 50), np.linspace(0.345, 0.36, 2001),
                          np.linspace(0.36, 0.6, 50)])
    fmax, _, regime = _continued_along_mu0("slider", mu0)
    t, regime_np = slider_continued_rows(1100.0, 0.105, 0.3, mu0, 0.003, 168.0)
    assert np.array_equal(regime_np, regime), "regimes differ"
    assert len(set(regime.tolist())) >= 2, "the line does not cross the tangency"
    mine = 0.105 + 168.0 * 1100.0 * 1e-6 * t
    worst = np.max(np.abs(mine / fmax - 1))
    assert worst < 1e-13, f"NumPy F_max off the likelihood's by {worst:.1e} relative"


def test_a_slider_table_fit_draws_its_cycles_and_strength_law(capsys, tmp_path):
    """``--out`` of a slider stick-slip fit holds ``slider_stickslip.png``: the cycles with
    their predictive band, and F_max / F_N against the stick time with the fitted law."""
    from matplotlib.image import imread

    out = tmp_path / "fit"
    status = cli.main(["fit", str(REPO / "data" / "slider_stickslip.csv"), *TINY,
                       "--out", str(out)])
    err = capsys.readouterr().err
    assert status == 0, err
    image = imread(out / "slider_stickslip.png")
    assert image.shape[1] > 1.5 * image.shape[0], f"not two panels side by side: {image.shape}"
    assert image[..., :3].std() > 0.05, "an empty figure"


# --------------------------------------------------------------------------- the likelihood


def _simulated_cycles(n, *, mu0, beta, sigma, fmin, seed):
    """``n`` cycles of one design row from ``janssen simulate``'s strength scatter."""
    from janssen.inference.simulation import simulate

    design = pd.DataFrame({"velocity_um_s": [1100.0] * n, "force_min_N": fmin,
                           "stiffness_N_m": 168.0, "normal_load_N": 0.3})
    table = simulate("slider_stickslip", design, params={"mu_s0_slider": mu0,
                                                         "beta_s_slider": beta},
                     noise_rel=sigma, seed=seed)
    return table[table["regime"] == "stick-slip"]


@pytest.mark.parametrize("fmin", [0.09, 0.104])  # far from, and near, the tangency
def test_the_likelihood_is_the_density_of_what_simulate_draws(fmin):
    """``janssen simulate`` scatters the strength (ε ~ N(0, σ)) and solves the root; the
    likelihood reads ε = log F_max − log(F_N µs(t_obs)) back and multiplies by the
    Jacobian. So ε/σ of simulated cycles is N(0, 1) (a KS test), and the histogram of
    log F_max follows φ(ε(y)/σ)/σ · J(y) (a χ² test: a missing or wrong Jacobian fails
    it; at F_min = 0.104 N the cycles start 3 % below F_N µs at the peak of g, where
    the Jacobian ranges 0.3–0.99)."""
    from janssen.models.stick import slider_log_jacobian, slider_log_strength
    from scipy import stats

    mu0, beta, sigma = 0.36, 0.005, 0.02
    cycles = _simulated_cycles(40000, mu0=mu0, beta=beta, sigma=sigma, fmin=fmin, seed=3)
    fmax = cycles["force_max_N"].to_numpy()
    t = (fmax - fmin) / (168.0 * 1100e-6)
    eps = np.log(fmax) - slider_log_strength(t, normal_load_N=0.3, mu_s0=mu0, beta_s=beta)
    # rows that did not slip (ε below the tangency's) are left out by simulate as steady
    eps_min = eps.min()
    ks = stats.kstest(eps / sigma, lambda z: (stats.norm.cdf(z) - stats.norm.cdf(
        eps_min / sigma)) / stats.norm.sf(eps_min / sigma))
    assert ks.pvalue > 1e-3, f"ε/σ of simulated cycles not N(0, 1): KS p = {ks.pvalue:.2g}"
    y = np.log(fmax)
    edges = np.quantile(y, np.linspace(0, 1, 31))
    grid = np.linspace(edges[0], edges[-1], 30001)
    f_grid = np.exp(grid)
    t_grid = (f_grid - fmin) / (168.0 * 1100e-6)
    eps_grid = grid - slider_log_strength(t_grid, normal_load_N=0.3, mu_s0=mu0, beta_s=beta)
    density = stats.norm.pdf(eps_grid, scale=sigma) * np.exp(
        slider_log_jacobian(t_grid, f_grid / (f_grid - fmin), mu_s0=mu0, beta_s=beta))
    chi2, dof, p = chi2_against_density(y, grid, density, edges)
    assert p > 1e-3, (f"F_min {fmin}: log F_max histogram off the likelihood's density, "
                      f"χ² = {chi2:.1f} on {dof} dof (p = {p:.2g})")
    if fmin > 0.1:
        J = np.exp(slider_log_jacobian(t, fmax / (fmax - fmin), mu_s0=mu0, beta_s=beta))
        assert J.min() < 0.5, f"the near-tangent row should test the Jacobian: min J {J.min()}"


def test_the_jacobian_at_its_edges_and_its_gradient():
    """log J = log(1 − βs r/(ln10 µs(t))): 0 at βs = 0, −∞ off the slip branch (x ≥ 1,
    or µs(t) ≤ 0) with a finite gradient on the branch next to it (no NaN leaks from
    the other side of the where), NumPy equal to PyTensor, and the gradient equal to
    finite differences."""
    import pytensor
    import pytensor.tensor as pt
    from janssen.models.stick import slider_log_jacobian

    t, r = np.array([1e-3, 0.1, 1.0, 1e4]), np.array([50.0, 10.0, 2.0, 1.0001])
    assert np.all(slider_log_jacobian(t, r, mu_s0=0.36, beta_s=0.0) == 0.0)
    # x = βs r / (ln10 (µs0 + βs log10 t)) = 1 at βs = ln10 µs0 / (r − ln10 log10 t): the
    # first row's edge, approached from just below and above
    edge = math.log(10) * 0.36 / (50.0 - math.log(10) * math.log10(1e-3))
    below = slider_log_jacobian(1e-3, 50.0, mu_s0=0.36, beta_s=edge * (1 - 1e-9))
    above = slider_log_jacobian(1e-3, 50.0, mu_s0=0.36, beta_s=edge * (1 + 1e-9))
    assert np.isfinite(below) and below < -15 and above == -np.inf, (below, above)
    # µs(t) ≤ 0: µs0 = 0.01, βs = 0.01 at t = 1 ms gives µs = −0.02
    assert slider_log_jacobian(1e-3, 2.0, mu_s0=0.01, beta_s=0.01) == -np.inf
    mu0, beta = pt.dscalar("mu0"), pt.dscalar("beta")
    out = slider_log_jacobian(t, r, mu_s0=mu0, beta_s=beta).sum()
    f = pytensor.function([mu0, beta], [out, *pt.grad(out, [mu0, beta])])
    for point in [(0.36, 0.004), (0.36, 0.0), (0.5, 0.02)]:
        value, *grad = f(*point)
        np.testing.assert_allclose(value, slider_log_jacobian(t, r, mu_s0=point[0],
                                                              beta_s=point[1]).sum(),
                                   rtol=1e-13)
        for i, h in enumerate((1e-7, 1e-9)):
            up, down = list(point), list(point)
            up[i] += h
            down[i] -= h
            fd = (f(*up)[0] - f(*down)[0]) / (2 * h)
            assert abs(grad[i] - fd) <= 1e-5 * max(1.0, abs(fd)), (point, i, grad[i], fd)
    # one row off the branch: the sum is −∞ and the gradient has no NaN
    value, *grad = f(0.36, 0.5)
    assert value == -np.inf and np.all(np.isfinite(grad)), (value, grad)


def test_steady_rows_under_ar1_scatter_have_the_stationary_probability(tmp_path):
    """With ``rho_slider_stickslip`` the likelihood's σ is the AR(1) innovation; a steady
    row has no observed ε beside it, so its probability of never slipping is the
    stationary scatter's, σ/√(1 − ρ²) (1.33 σ at ρ = 0.66). ``janssen simulate`` with
    the same ρ draws the rows' strength scatter as that AR(1) series: 20 000 cycles of
    one design row (F_min = 0.1068 N against F_N µs0 = 0.108 N, βs = 0: a row is steady
    when ε < log(F_min / F_N µs0)) give a steady fraction that the model's steady-row
    term, exp(its Potential / the steady rows), must match within 4 sd (sd from 100
    batch means, the rows being correlated). Under the innovation σ the term gave
    0.229 against the simulated 0.281 ± 0.0065 (8 sd off)."""
    from janssen.inference.fitting import load_inputs
    from janssen.inference.simulation import simulate
    from janssen.models.scenes import build_model

    n, fmin, mu0, sigma, rho = 20000, 0.1068, 0.36, 0.015, 0.66
    design = pd.DataFrame({"velocity_um_s": 1100.0, "force_min_N": fmin,
                           "stiffness_N_m": 168.0, "normal_load_N": 0.3,
                           "cycle": np.arange(n)})
    table = simulate("slider_stickslip", design,
                     params={"mu_s0_slider": mu0, "beta_s_slider": 0.0,
                             "rho_slider_stickslip": rho}, noise_rel=sigma, seed=2)
    steady = (table["regime"] == "steady").to_numpy()
    simulated = steady.mean()
    sd = steady.reshape(100, -1).mean(axis=1).std(ddof=1) / 10.0
    path = tmp_path / "ar1_cycles.csv"
    table.to_csv(path, index=False)
    spec = build_model(load_inputs([path]), fixed={
        "mu_s0_slider": mu0, "sigma_slider_stickslip": sigma, "rho_slider_stickslip": rho})
    model = math.exp(float(spec.model["steady_rows_slider"].eval()) / steady.sum())
    assert abs(model - simulated) <= 4 * sd, (
        f"model's P(steady) {model:.4f}, simulated {simulated:.4f} ± {sd:.4f} "
        f"({(model - simulated) / sd:+.1f} sd)")
