"""Stick-slip solver, eqs. (2)–(3): the larger root of g(t) = S(t) − F_min − kVt.

The reference (``helpers.references.StickProblem``) writes ``g`` directly in mpmath and
finds its last + → − sign change on a log grid of ``t`` (1e-8 s … 1e13 s),
refined by ``mpmath.findroot``; the transition (two roots merging) solves
``S − tS′ = F_min``, ``kV_c = S′(t_c)``. Every test below states what it
proves. Cost: the mpmath references take ~5 s; the PyTensor gradient checks
and the PyMC model compile in a few seconds more.
"""

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from helpers.checks import assert_rel, check_grad, run
from helpers.references import StickProblem, mp, mp_janssen, mpf
from janssen.models import PAPER, Constants
from janssen.models.friction import aging_exponent
from janssen.models.janssen import janssen_force
from janssen.models.special import dlog_exprel
from janssen.models.stick import (
    HORIZON_S,
    Regime,
    peak_rows,
    peak_slope_rows,
    solve_stick_time,
    stick_gap,
    stick_rows,
    strength,
)
from janssen.models.stick import RTOL as SOLVER_RTOL
from janssen.models.stick_loops import loops
from janssen.models.stick_ops import peak_tensor, stick_time_tensor

# The Op's perform is Python (the NumPy solver); under the Numba backend PyTensor says so.
pytestmark = pytest.mark.filterwarnings("ignore:Numba will use object mode:UserWarning")

RTOL_T = 1e-8  # the bound for the stick time and F_max
K_N_M = PAPER.stiffness_N_m
R = PAPER.radius_m
#: The paper's column: H = 4.3 R, K µs0 = 1.08 × 0.17, K βs = 1.08 × 0.018 (α = 0.073).
COLUMN = {"height_m": 0.077, "p_s0": 1.08 * 0.17, "q_s": 1.08 * 0.018}
S_1S = float(strength(1.0, **COLUMN))  # strength after 1 s [N]
VELOCITIES = np.logspace(-3, 1, 13)  # µm/s: 1 nm/s … 10 µm/s
ARGS = ("velocity_um_s", "force_min_N", "height_m", "p_s0", "q_s")


def load_rate(v_um_s):
    return K_N_M * np.asarray(v_um_s) * 1e-6


def rows_of(batch):
    """Split a dict of broadcastable arrays into a list of per-row dicts of floats."""
    arrays = np.broadcast_arrays(*(np.asarray(batch[k], float) for k in ARGS))
    return [dict(zip(ARGS, (float(a.flat[i]) for a in arrays), strict=True))
            for i in range(arrays[0].size)]


def batch_of(rows):
    return {k: np.array([r[k] for r in rows]) for k in ARGS}


def mp_root(row, **scan):
    root = StickProblem(**row).larger_root(**{"n": 200, **scan})
    return math.nan if root is None else float(root)


# ---------------------------------------------------------------------------
# rows whose stick time spans 1e-2 s … 1e6 s at every velocity
# ---------------------------------------------------------------------------


def _slope_ratio(v, t, h, p0, q):
    """S′(t)/(kV) and S(t) in float64 (used only to design test rows)."""
    s = float(strength(t, height_m=h, p_s0=p0, q_s=q))
    x = 2 * (p0 + q * math.log10(t)) * h / R
    ds_dt = s * float(dlog_exprel(x)) * 2 * h * q / (R * math.log(10) * t)
    return ds_dt / float(load_rate(v)), s


def designed_row(v, t_target, p0=0.1836, q_max=1.08 * 0.018):
    """A row whose larger root is ``t_target``: q_s (≤ the paper's) makes
    S′(t) = kV/2 there (so g′ = −kV/2 < 0), then F_min = S(t) − kVt. The first of
    H = 7.7, 20, 50 cm that leaves F_min ≥ 0.1 S is used."""
    for h in (0.077, 0.2, 0.5):
        lo, hi = 0.0, q_max
        if _slope_ratio(v, t_target, h, p0, hi)[0] > 0.5:
            for _ in range(80):
                mid = (lo + hi) / 2
                lo, hi = (lo, mid) if _slope_ratio(v, t_target, h, p0, mid)[0] > 0.5 else (mid, hi)
        q = hi if lo == 0 else lo
        s = _slope_ratio(v, t_target, h, p0, q)[1]
        f_min = s - float(load_rate(v)) * t_target
        if f_min >= 0.1 * s:
            return {"velocity_um_s": v, "force_min_N": f_min, "height_m": h, "p_s0": p0,
                    "q_s": q}
    raise AssertionError(f"no test row for V={v}, t={t_target}")


# Numerical stress rows, not all physical: 1e6 s at 10 µm/s needs H = 50 cm and
# F_min ≈ 2.5e7 N, and 1e-2 s at 1 nm/s a force amplitude kVt of 4e-7 N.
DESIGN_V = np.logspace(-3, 1, 5)
DESIGN_T = np.logspace(-2, 6, 9)
DESIGNED = [designed_row(v, t) for v in DESIGN_V for t in DESIGN_T]


@pytest.fixture(scope="module")
def velocity_grid():
    """The paper's column over V = 1 nm/s … 10 µm/s, F_min = 0.5 and 0.9 S(1 s)."""
    rows = rows_of({"velocity_um_s": VELOCITIES[:, None],
                    "force_min_N": S_1S * np.array([0.5, 0.9])[None, :], **COLUMN})
    return rows, np.array([mp_root(r) for r in rows])


@pytest.fixture(scope="module")
def designed_grid():
    """5 velocities × stick times 1e-2 s … 1e6 s (DESIGNED), with mpmath roots."""
    return DESIGNED, np.array([mp_root(r) for r in DESIGNED])


@pytest.mark.parametrize("grid", ["velocity_grid", "designed_grid"])
def test_stick_time_and_force_max_match_mpmath(grid, request):
    """t_stick and F_max = F_min + kV t_stick equal the mpmath root to 1e-8 relative,
    on the paper's column over 1 nm/s … 10 µm/s and on rows spanning 1e-2 … 1e6 s."""
    rows, ref = request.getfixturevalue(grid)
    assert np.all(np.isfinite(ref)), "the mpmath reference found no root for some rows"
    sol = solve_stick_time(**batch_of(rows))
    assert np.all(sol.regime == Regime.STICK_SLIP), f"regimes {sol.regime}"
    where = [(r["velocity_um_s"], r["force_min_N"]) for r in rows]
    assert_rel(sol.t_stick_s, ref, RTOL_T, "t_stick vs mpmath", where=where)
    v, f_min = batch_of(rows)["velocity_um_s"], batch_of(rows)["force_min_N"]
    ref_fmax = [float(mpf(f) + mpf(K_N_M) * mpf(vv) / 10**6 * mpf(t))
                for f, vv, t in zip(f_min, v, ref, strict=True)]
    assert_rel(sol.force_max_N, ref_fmax, RTOL_T, "F_max vs mpmath", where=where)


def test_designed_rows_cover_every_decade_of_stick_time(designed_grid):
    """The test rows really do stick from 1e-2 s to 1e6 s at each of 1 nm/s … 10 µm/s."""
    rows, ref = designed_grid
    got = np.reshape(ref, (DESIGN_V.size, DESIGN_T.size))
    assert_rel(got, np.broadcast_to(DESIGN_T, got.shape), 1e-7,
               "designed stick times (mpmath) vs their targets")
    assert got.min() <= 1.01e-2 and got.max() >= 0.99e6, f"range {got.min()}…{got.max()}"


@pytest.mark.parametrize("grid", ["velocity_grid", "designed_grid"])
def test_result_is_the_larger_root_where_g_falls_through_zero(grid, request):
    """At the solver's t: g(t) ≈ 0 (|g| ≤ 1e-10·kVt, plus the float64 rounding of g,
    8 ulp of S + F_min), g′(t) < 0, and g changes sign from + to − across t (1e-7
    relative on either side): the slip, not the first crossing."""
    rows, _ = request.getfixturevalue(grid)
    t = solve_stick_time(**batch_of(rows)).t_stick_s
    for row, ts in zip(rows, t, strict=True):
        prob = StickProblem(**row)
        g, slope = prob.gap(mpf(ts)), prob.gap_slope(mpf(ts))
        bound = 1e-10 * prob.load_rate * mpf(ts) + 8 * np.finfo(float).eps * (
            prob.strength(mpf(ts))[0] + prob.force_min)
        assert abs(g) <= bound, f"g(t)={float(g):.3e} N > {float(bound):.1e} at {row}, t={ts}"
        assert slope < 0, f"g′(t) = {float(slope):.3e} ≥ 0 at {row}: not the larger root"
        before, after = prob.gap(mpf(ts) * (1 - mpf(1e-7))), prob.gap(mpf(ts) * (1 + mpf(1e-7)))
        assert before > 0 > after, f"g does not fall through 0 at t={ts}: {before}, {after}"


# ---------------------------------------------------------------------------
# the transition: two roots merging
# ---------------------------------------------------------------------------

_SLOW_AGING = {"height_m": 0.077, "p_s0": 0.1836, "q_s": 0.005}
#: Transitions at t_c = 2.2 s (V_c = 4.8 µm/s), 8.2 s (1.4 µm/s) and 178 s (16 nm/s).
TANGENCY_CASES = {
    "paper, F_min=0.99 S(1s)": {**COLUMN, "force_min_N": 0.99 * S_1S},
    "paper, F_min=1.05 S(1s)": {**COLUMN, "force_min_N": 1.05 * S_1S},
    "q_s=0.005, F_min=1.05 S(1s)": {
        **_SLOW_AGING, "force_min_N": 1.05 * float(strength(1.0, **_SLOW_AGING))},
}


@pytest.fixture(scope="module", params=list(TANGENCY_CASES))
def tangency(request):
    """A tangency case with its mpmath double root t_c and transition velocity V_c, and
    V_c located by bisection on the NumPy solver's regime."""
    case = TANGENCY_CASES[request.param]
    t_c, v_c = StickProblem(velocity_um_s=1.0, **case).tangency()

    def regime(v):
        return int(solve_stick_time(velocity_um_s=v, **case).regime)

    lo, hi = float(v_c) / 10, float(v_c) * 10
    assert regime(lo) == Regime.STICK_SLIP and regime(hi) == Regime.STEADY, (
        f"V_c/10 gives {regime(lo)}, 10 V_c gives {regime(hi)}: no bracket for bisection")
    for _ in range(200):
        mid = math.sqrt(lo * hi)
        if mid in (lo, hi):
            break
        lo, hi = (mid, hi) if regime(mid) == Regime.STICK_SLIP else (lo, mid)
    return {"case": case, "t_c": t_c, "v_c": float(v_c), "v_c_bisected": lo,
            "name": request.param}


def test_transition_velocity_by_bisection_matches_mpmath(tangency):
    """The velocity where the solver switches STICK_SLIP → STEADY is the mpmath V_c at
    which the two roots merge, to 1e-10 relative."""
    assert_rel(tangency["v_c_bisected"], tangency["v_c"], 1e-10,
               f"V_c by bisection ({tangency['name']})")


@pytest.mark.parametrize("delta", [1e-10, 1e-8, 1e-6, 1e-4])
def test_just_below_tangency_the_root_exists_near_the_double_root(tangency, delta):
    """At V = V_c(1 − δ) the row sticks; t equals the mpmath larger root (1e-8) and lies
    right of the double root by ≈ √(2δ/(1−α)) t_c: between 0.5 √δ and 2 √δ."""
    case, t_c = tangency["case"], float(tangency["t_c"])
    v = tangency["v_c"] * (1 - delta)
    sol = solve_stick_time(velocity_um_s=v, **case)
    assert sol.regime == Regime.STICK_SLIP, f"δ={delta}: regime {Regime(int(sol.regime)).name}"
    ref = mp_root({"velocity_um_s": v, **case}, log10_lo=math.log10(t_c), log10_hi=13)
    assert_rel(sol.t_stick_s, ref, RTOL_T, f"t just below tangency, δ={delta}")
    shift = (float(sol.t_stick_s) - t_c) / t_c / math.sqrt(delta)
    assert 0.5 < shift < 2.0, f"δ={delta}: (t − t_c)/t_c = {shift:.3f} √δ, not ≈ 1.4 √δ"


@pytest.mark.xfail(reason="float64 limit, not a solver bug: at δ = 1e-14 the peak of g "
                   "(kV_c t_c δ ≈ 4e-15 N) is at the rounding noise of g, so t is fixed "
                   "only to 3e-8 … 2e-7, not 1e-8 (the regime is still right)", strict=False)
def test_at_1e14_below_tangency_the_root_is_known_to_1e8(tangency):
    """Known limit: at V = V_c(1 − 1e-14) the row sticks, but t matches the mpmath root
    only to 3e-8 … 2e-7 (the rounding of g, ~1e-15 N, over |g′| ∝ √δ)."""
    case, t_c = tangency["case"], float(tangency["t_c"])
    v = tangency["v_c"] * (1 - 1e-14)
    sol = solve_stick_time(velocity_um_s=v, **case)
    assert sol.regime == Regime.STICK_SLIP, Regime(int(sol.regime)).name
    ref = mp_root({"velocity_um_s": v, **case}, log10_lo=math.log10(t_c), log10_hi=13)
    assert_rel(sol.t_stick_s, ref, RTOL_T, "t at δ = 1e-14 below tangency")


@pytest.mark.parametrize("delta", [1e-9, 1e-6, 1e-3])
def test_just_above_tangency_the_regime_is_steady(tangency, delta):
    """At V = V_c(1 + δ) there is no root: STEADY, with NaN t_stick and F_max."""
    sol = solve_stick_time(velocity_um_s=tangency["v_c"] * (1 + delta), **tangency["case"])
    assert sol.regime == Regime.STEADY, f"δ={delta}: regime {Regime(int(sol.regime)).name}"
    assert np.isnan(sol.t_stick_s) and np.isnan(sol.force_max_N), f"t={sol.t_stick_s}"


# ---------------------------------------------------------------------------
# typed outcomes and special cases
# ---------------------------------------------------------------------------


def test_no_root_gives_steady_and_nan():
    """Both ways of having no root give STEADY and NaN: F_min above the strength at the
    horizon (t₀ ≤ 0), and V ten times above the transition (Newton passes the peak of g);
    the mpmath scan confirms neither has a root."""
    f_far = float(strength(HORIZON_S, **COLUMN)) * 1.01
    t_c, v_c = StickProblem(velocity_um_s=1.0, force_min_N=0.99 * S_1S, **COLUMN).tangency()
    batch = {"velocity_um_s": np.array([1.0, 10 * float(v_c)]),
             "force_min_N": np.array([f_far, 0.99 * S_1S]), **COLUMN}
    sol = solve_stick_time(**batch)
    assert np.all(sol.regime == Regime.STEADY), f"regimes {sol.regime}"
    assert np.all(np.isnan(sol.t_stick_s)) and np.all(np.isnan(sol.force_max_N)), (
        f"t={sol.t_stick_s}, F_max={sol.force_max_N} should be NaN")
    for row in rows_of(batch):
        assert np.isnan(mp_root(row)), f"mpmath finds a root for {row}"


@pytest.mark.parametrize("alpha", [1.0, 1.5, 10.0])
def test_alpha_at_least_one_never_slips(alpha):
    """α = 2 log10(e) H q_s / R ≥ 1 (strength can outgrow the load): NEVER_SLIPS, NaN t."""
    q = alpha * R * math.log(10) / (2 * COLUMN["height_m"])
    assert_rel(aging_exponent(COLUMN["height_m"], K=1.0, beta_s=q), alpha, 1e-14, "α")
    sol = solve_stick_time(velocity_um_s=1.0, force_min_N=0.5 * S_1S,
                           height_m=COLUMN["height_m"], p_s0=COLUMN["p_s0"], q_s=q)
    assert sol.regime == Regime.NEVER_SLIPS, f"α={alpha}: {Regime(int(sol.regime)).name}"
    assert np.isnan(sol.t_stick_s) and np.isnan(sol.force_max_N), (
        f"t={sol.t_stick_s}, F_max={sol.force_max_N} should be NaN")


def test_root_beyond_the_horizon_never_slips():
    """A root past HORIZON_S = 1e12 s (here q_s = 0, t = 1e13 s) is NEVER_SLIPS."""
    s0 = float(janssen_force(COLUMN["height_m"], p=COLUMN["p_s0"]))
    v = 1.0 / (K_N_M * 1e-6 * 1e13)  # (S0 − F_min)/(kV) = 1e13 s with S0 − F_min = 1 N
    sol = solve_stick_time(velocity_um_s=v, force_min_N=s0 - 1.0, height_m=COLUMN["height_m"],
                           p_s0=COLUMN["p_s0"], q_s=0.0)
    assert sol.regime == Regime.NEVER_SLIPS, Regime(int(sol.regime)).name


def test_no_aging_gives_the_closed_form_root():
    """q_s = 0: the strength is constant S0 = F₊₁(H; p_s0), g is linear and
    t = (S0 − F_min)/(kV) (mpmath S0, 1e-12 relative); F_min > S0 is STEADY."""
    s0 = mp_janssen(COLUMN["height_m"], COLUMN["p_s0"], 1)
    f_min = np.array([0.5, 0.9, 0.999]) * float(s0)
    v = VELOCITIES[:, None]
    sol = solve_stick_time(velocity_um_s=v, force_min_N=f_min, height_m=COLUMN["height_m"],
                           p_s0=COLUMN["p_s0"], q_s=0.0)
    ref = np.array([[float((s0 - mpf(f)) / (mpf(K_N_M) * mpf(vv) / 10**6)) for f in f_min]
                    for vv in VELOCITIES])
    assert np.all(sol.regime == Regime.STICK_SLIP), f"regimes {sol.regime}"
    assert_rel(sol.t_stick_s, ref, 1e-12, "q_s = 0 closed form")
    above = solve_stick_time(velocity_um_s=1.0, force_min_N=1.001 * float(s0),
                             height_m=COLUMN["height_m"], p_s0=COLUMN["p_s0"], q_s=0.0)
    assert above.regime == Regime.STEADY, Regime(int(above.regime)).name


def test_negative_aging_and_non_finite_inputs_raise():
    """q_s < 0 (strength weakening with time) is outside the model: ValueError, as is any
    non-finite input."""
    good = {"velocity_um_s": 1.0, "force_min_N": 0.5 * S_1S, **COLUMN}
    with pytest.raises(ValueError, match="non-negative"):
        solve_stick_time(**{**good, "q_s": np.array([0.01, -1e-12])})
    for name in ARGS:
        with pytest.raises(ValueError, match="finite"):
            solve_stick_time(**{**good, name: np.nan})


def test_vectorised_equals_loop():
    """A broadcast batch (V (7,1) × F_min (1,4), mixing STICK_SLIP and STEADY, plus an α ≥ 1
    column) gives the regimes of a scalar loop exactly and its times to 1e-13 (rows share
    the iteration count, so the last bits may differ)."""
    v = np.logspace(-3, 1, 7)[:, None, None]
    f_min = S_1S * np.array([0.5, 0.9, 0.99, 5.0])[None, :, None]
    q = np.array([COLUMN["q_s"], 0.3])[None, None, :]  # 0.3 gives α = 1.1
    batch = {"velocity_um_s": v, "force_min_N": f_min, "height_m": COLUMN["height_m"],
             "p_s0": COLUMN["p_s0"], "q_s": q}
    sol = solve_stick_time(**batch)
    assert sol.t_stick_s.shape == sol.regime.shape == (7, 4, 2), sol.t_stick_s.shape
    loop = [solve_stick_time(**row) for row in rows_of(batch)]
    regimes = np.array([int(s.regime) for s in loop]).reshape(sol.regime.shape)
    assert np.array_equal(sol.regime, regimes), f"batched {sol.regime} vs looped {regimes}"
    assert set(np.unique(regimes)) == set(Regime), "the batch should hold all three regimes"
    times = np.array([float(s.t_stick_s) for s in loop]).reshape(sol.t_stick_s.shape)
    stick = regimes == Regime.STICK_SLIP
    assert np.all(np.isnan(sol.t_stick_s[~stick])), f"{sol.t_stick_s[~stick]} should be NaN"
    assert_rel(sol.t_stick_s[stick], times[stick], 1e-13, "batched vs looped t_stick")


def test_solver_raises_no_floating_point_warning():
    """Ordinary rows (sticking, steady, α ≥ 1) solve with NumPy errors set to 'raise'."""
    batch = {"velocity_um_s": np.array([1e-3, 1.0, 10.0, 1.0]),
             "force_min_N": S_1S * np.array([0.5, 0.9, 0.99, 0.5]),
             "height_m": COLUMN["height_m"], "p_s0": COLUMN["p_s0"],
             "q_s": np.array([COLUMN["q_s"]] * 3 + [0.3])}
    with np.errstate(all="raise"):
        sol = solve_stick_time(**batch)
    assert list(sol.regime) == [0, 0, 1, 2], sol.regime


# ---------------------------------------------------------------------------
# S(t) and g(t) as forward functions
# ---------------------------------------------------------------------------

GAP_POINT = {
    "t_s": np.array([1e-2, 1.0, 3e3, 1e6]),
    "velocity_um_s": np.array([10, 1, 0.1, 1e-3]),
    "force_min_N": np.array([8.0, 8.0, 5.0, 8.0]),
    "height_m": np.array([0.02, 0.077, 0.077, 0.3]),
    "p_s0": np.array([0.15, 0.1836, 0.2, 0.1836]),
    "q_s": np.array([0.0, 0.0194, 0.01, 0.03]),
}


def test_strength_and_gap_match_mpmath():
    """S(t) and g(t) equal the mpmath formulas to 1e-10 relative (g to 1e-10 of S)."""
    p = GAP_POINT
    s = strength(p["t_s"], height_m=p["height_m"], p_s0=p["p_s0"], q_s=p["q_s"])
    g = stick_gap(**p)
    for i in range(p["t_s"].size):
        row = {k: p[k][i] for k in ARGS}
        prob = StickProblem(**row)
        s_ref = prob.strength(mpf(p["t_s"][i]))[0]
        assert_rel(s[i], float(s_ref), 1e-10, f"S(t) at row {i}")
        g_ref = float(prob.gap(mpf(p["t_s"][i])))
        assert abs(g[i] - g_ref) <= 1e-10 * float(s_ref), f"g(t) row {i}: {g[i]} vs {g_ref}"


def test_gap_on_every_input_type_and_its_gradient(input_kind):
    """g(t) gives NumPy's values on every input type (1e-13 of S), and its gradient in
    all six arguments matches finite differences (1e-6)."""
    def gap(**kw):
        return stick_gap(kw.pop("t_s"), **kw)

    got = run(gap, input_kind, GAP_POINT)
    want = gap(**GAP_POINT)
    s = strength(GAP_POINT["t_s"], height_m=GAP_POINT["height_m"], p_s0=GAP_POINT["p_s0"],
                 q_s=GAP_POINT["q_s"])
    assert np.all(np.abs(got - want) <= 1e-13 * s), f"{input_kind}: {got} vs {want}"
    if input_kind == "TensorVariable":
        check_grad(gap, GAP_POINT, rtol=1e-6, atol=1e-12, h_rel=1e-6,
                   h_floor={**dict.fromkeys(GAP_POINT, 0.0), "q_s": 1e-3})


def test_strength_on_every_input_type_and_its_gradient(input_kind):
    """S(t) gives NumPy's values on every input type (1e-13) and its gradient in t, H,
    p_s0, q_s matches finite differences (1e-6)."""
    point = {k: GAP_POINT[k] for k in ("t_s", "height_m", "p_s0", "q_s")}

    def s_of(t_s, **kw):
        return strength(t_s, **kw)

    assert_rel(run(s_of, input_kind, point), s_of(**point), 1e-13, f"S(t) on {input_kind}")
    if input_kind == "TensorVariable":
        check_grad(s_of, point, rtol=1e-6, h_rel=1e-6,
                   h_floor={**dict.fromkeys(point, 0.0), "q_s": 1e-3})


# ---------------------------------------------------------------------------
# the PyTensor Op: values, implicit-function gradient, PyMC
# ---------------------------------------------------------------------------

#: Sticking rows at 1 nm/s, 0.1 µm/s and 10 µm/s, and at a taller column.
GRAD_ROWS = [
    {"velocity_um_s": 1e-3, "force_min_N": 0.9 * S_1S, **COLUMN},
    {"velocity_um_s": 0.1, "force_min_N": 0.5 * S_1S, **COLUMN},
    {"velocity_um_s": 10.0, "force_min_N": 0.9 * S_1S, **COLUMN},
    {**DESIGNED[-10]},  # V = 1 µm/s, t = 1e6 s, H = 50 cm
]
#: Rows without a slip: F_min above S(horizon), V above the transition, α ≥ 1, q_s < 0.
NO_SLIP_ROWS = [
    {"velocity_um_s": 1.0, "force_min_N": 40.0, **COLUMN},
    {"velocity_um_s": 10.0, "force_min_N": 0.99 * S_1S, **COLUMN},
    {"velocity_um_s": 1.0, "force_min_N": 0.5 * S_1S, **{**COLUMN, "q_s": 0.3}},
    {"velocity_um_s": 1.0, "force_min_N": 0.5 * S_1S, **{**COLUMN, "q_s": -0.01}},
]


def stick_op(**kw):
    return stick_time_tensor(**kw)


def test_op_values_equal_the_numpy_solver(input_kind):
    """stick_time_tensor gives the NumPy solver's t (0 where there is no slip) and
    regime, for ndarray, TensorConstant and TensorVariable inputs."""
    rows = GRAD_ROWS + NO_SLIP_ROWS[:3]
    t, regime = run(stick_op, input_kind, batch_of(rows))
    sol = solve_stick_time(**batch_of(rows))
    assert np.array_equal(regime, sol.regime), f"{input_kind}: {regime} vs {sol.regime}"
    want = np.where(sol.regime == Regime.STICK_SLIP, sol.t_stick_s, 0.0)
    assert_rel(t, want, SOLVER_RTOL, f"Op t_stick on {input_kind}")


def test_op_proposal_with_negative_aging_is_no_slip_not_an_error():
    """A sampler proposal q_s < 0 makes the Op return t = 0, NEVER_SLIPS (no exception)."""
    t, regime = run(stick_op, "TensorVariable", batch_of(NO_SLIP_ROWS[3:]))
    assert t[0] == 0.0 and regime[0] == Regime.NEVER_SLIPS, (t, regime)


def test_op_row_outside_the_model_leaves_the_other_rows_alone():
    """Regression: one row with q_s < 0 or a NaN input (a per-row humidity slope can push
    q_s below 0 in one row only) is NEVER_SLIPS with t = 0, while the other rows keep
    their stick times (the Op used to return t = 0 for the whole batch)."""
    rows = batch_of([GRAD_ROWS[1], NO_SLIP_ROWS[3], GRAD_ROWS[2],
                     {**GRAD_ROWS[2], "force_min_N": math.nan}])
    t, regime = run(stick_op, "TensorVariable", rows)
    assert list(regime) == [Regime.STICK_SLIP, Regime.NEVER_SLIPS, Regime.STICK_SLIP,
                            Regime.NEVER_SLIPS], regime
    assert t[1] == 0.0 and t[3] == 0.0, t
    want = solve_stick_time(**batch_of([GRAD_ROWS[1], GRAD_ROWS[2]])).t_stick_s
    assert_rel(t[[0, 2]], want, SOLVER_RTOL, "valid rows beside rows outside the model")


def test_op_with_other_constants_uses_them():
    """A different probe stiffness gives a separate Op whose values follow the solver."""
    stiff = Constants(stiffness_N_m=2e5)
    rows = batch_of(GRAD_ROWS[:3])
    t, _ = run(lambda **kw: stick_time_tensor(**kw, constants=stiff), "TensorVariable", rows)
    sol = solve_stick_time(**rows, constants=stiff)
    assert_rel(t, np.nan_to_num(sol.t_stick_s, nan=0.0), SOLVER_RTOL, "k = 2e5 N/m")
    assert not np.allclose(t, solve_stick_time(**rows).t_stick_s), "constants were ignored"


def test_op_gradient_matches_finite_differences():
    """∂t/∂(V, F_min, H, p_s0, q_s) by the implicit-function theorem matches central
    differences to 1e-6 relative, at 1 nm/s (t = 2e5 s), 0.1 and 10 µm/s, and t = 1e6 s."""
    check_grad(stick_op, batch_of(GRAD_ROWS), rtol=1e-6, h_rel=1e-6, h_floor=0.0)


def test_op_gradient_near_tangency_matches_finite_differences():
    """Near (not at) the transition, V = V_c(1 − 1e-3), where ∂t/∂θ grows like δ^(−1/2):
    the gradient still matches central differences (step 1e-7, relative 1e-6)."""
    rows = []
    for case in list(TANGENCY_CASES.values())[:2]:
        _, v_c = StickProblem(velocity_um_s=1.0, **case).tangency()
        rows.append({"velocity_um_s": float(v_c) * (1 - 1e-3), **case})
    check_grad(stick_op, batch_of(rows), rtol=1e-6, h_rel=1e-7, h_floor=0.0)


#: Rows for the peak of g: the gradient rows (interior maxima), a short column whose
#: Janssen argument x < 1 (the series branch of d² and d³ log exprel), and a row
#: above the transition (no root: the maximum of g is negative).
PEAK_ROWS = GRAD_ROWS + [
    {"velocity_um_s": 0.01, "force_min_N": 0.05, "height_m": 0.004, "p_s0": 0.18,
     "q_s": 0.02},
    {"velocity_um_s": 10.0, "force_min_N": 1.05 * S_1S, **COLUMN},
]


@pytest.mark.parametrize("output, name", [(0, "t_peak"), (1, "gap"), (2, "curvature")])
def test_peak_tensor_gradient_matches_finite_differences(output, name):
    """t_peak (implicit function of g′ = 0), G = g(t_peak) and c = −g″(t_peak) have the
    gradients of their values: central differences (step 1e-4 relative: G is a
    difference of forces ~1000× larger than its slope in q_s at the short column)
    agree to 1e-6 relative in every input, on both sides of the Janssen argument's
    series switch and past the transition (the loop's closed-form ∂g′/∂θ, ∂g″/∂θ
    replace symbolic derivatives). c's gradient is the total one, with the peak moving
    (before, ∂c/∂θ at the fixed t_peak: 0.0201 against the true −0.0202 in q_s)."""
    check_grad(lambda **kw: peak_tensor(**kw), batch_of(PEAK_ROWS), rtol=1e-6, h_rel=1e-4,
               h_floor=0.0, output=output)


def test_peak_slopes_are_the_mpmath_derivatives_of_g():
    """At t_peak the loop's g′ vanishes (to 1e-10 of kV) and its g″ and g‴ are mpmath's
    derivatives of g(t) to 1e-9 relative."""
    rows = batch_of(PEAK_ROWS)
    t, d1, d2, d3, _ = peak_slope_rows(rows["velocity_um_s"], rows["height_m"],
                                       rows["p_s0"], rows["q_s"])
    for i, row in enumerate(PEAK_ROWS):
        problem = StickProblem(**row)
        want2, want3 = (float(mp.diff(problem.gap, mpf(t[i]), k)) for k in (2, 3))
        assert abs(d1[i]) <= 1e-10 * load_rate(row["velocity_um_s"]), (
            f"row {i}: g′(t_peak) = {d1[i]!r}, not 0")
        assert abs(d2[i] / want2 - 1) < 1e-9, f"row {i}: g″ = {d2[i]!r}, mpmath {want2!r}"
        assert abs(d3[i] / want3 - 1) < 1e-9, f"row {i}: g‴ = {d3[i]!r}, mpmath {want3!r}"


def test_op_gradient_equals_the_mpmath_implicit_derivative():
    """The Op's ∂t/∂θ equals −(∂g/∂θ)/(∂g/∂t) evaluated in mpmath at the mpmath root
    (independent of FD step choices), to 1e-8 relative."""
    import pytensor
    import pytensor.tensor as pt

    rows = GRAD_ROWS[:3]
    tensors = {k: pt.dvector(k) for k in ARGS}
    t, _ = stick_time_tensor(**tensors)
    f = pytensor.function(list(tensors.values()), pt.grad(t.sum(), list(tensors.values())))
    grads = dict(zip(ARGS, f(*batch_of(rows).values()), strict=True))
    for i, row in enumerate(rows):
        prob = StickProblem(**row)
        root = prob.larger_root()
        slope = prob.gap_slope(root)
        for name in ARGS:
            def g_of(theta, name=name, row=row, root=root):
                return StickProblem(**{**row, name: theta}).gap(root)

            ref = -mp.diff(g_of, mpf(row[name])) / slope
            assert_rel(grads[name][i], float(ref), 1e-8, f"∂t/∂{name} at row {i}")


def test_op_rows_without_a_slip_have_zero_gradient_and_no_nan():
    """Steady, α ≥ 1, and q_s < 0 rows give t = 0 and exactly zero, finite gradients, and
    do not disturb the gradient of a sticking row in the same batch."""
    rows = NO_SLIP_ROWS + GRAD_ROWS[1:2]
    report = check_grad(stick_op, batch_of(rows), rtol=1e-6, h_rel=1e-6, h_floor=0.0)
    n = len(NO_SLIP_ROWS)
    for name, (ad, _) in report.items():
        assert np.all(ad[:n] == 0.0), f"∂t/∂{name} of no-slip rows: {ad[:n]}"
        assert ad[n, n] != 0.0, f"∂t/∂{name} of the sticking row vanished"


def test_op_inside_a_pymc_model_has_finite_logp_and_dlogp():
    """A tiny PyMC model (p_s0, q_s free; F_max observed on four rows, one of them steady)
    compiles model.logp and model.dlogp; both are finite at the initial point and the
    gradient matches finite differences of logp (1e-6)."""
    import pymc as pm

    rows = GRAD_ROWS[:3] + NO_SLIP_ROWS[1:2]
    data = batch_of(rows)
    f_max_obs = np.where(np.isnan(solve_stick_time(**data).force_max_N), data["force_min_N"],
                         solve_stick_time(**data).force_max_N) * 1.01
    with pm.Model() as model:
        p_s0 = pm.Normal("p_s0", 0.18, 0.02)
        q_s = pm.HalfNormal("q_s", 0.02)
        t, _ = stick_time_tensor(velocity_um_s=data["velocity_um_s"],
                                 force_min_N=data["force_min_N"], height_m=data["height_m"],
                                 p_s0=p_s0, q_s=q_s)
        f_max = data["force_min_N"] + load_rate(data["velocity_um_s"]) * t
        pm.Normal("obs", mu=f_max, sigma=0.05, observed=f_max_obs)
    logp, dlogp = model.compile_logp(), model.compile_dlogp()
    point = model.initial_point()
    point.update({"p_s0": np.float64(0.1836), "q_s_log__": np.float64(np.log(0.0194))})
    value, grad = float(logp(point)), np.asarray(dlogp(point))
    assert np.isfinite(value) and np.all(np.isfinite(grad)), f"logp={value}, dlogp={grad}"
    names = [v.name for v in model.value_vars]
    for j, name in enumerate(names):
        h = 1e-6 * max(abs(float(point[name])), 1.0)
        up, down = dict(point), dict(point)
        up[name], down[name] = point[name] + h, point[name] - h
        fd = (float(logp(up)) - float(logp(down))) / (2 * h)
        assert abs(grad[j] - fd) <= 1e-6 * max(abs(fd), 1.0), (
            f"dlogp/d{name} = {grad[j]!r} vs FD {fd!r}")


# ---------------------------------------------------------------------------
# one loop, two runners: compiled (Numba) = interpreted (Python)
# ---------------------------------------------------------------------------
# Moved from test_stability.py (now in tests/inference/validation/), where the compiled
# kernels were a second copy checked against a vectorised NumPy solver; the loops of
# stick_loops are now the only copy, so the check is that Numba runs them as Python does.


def _rows(n=20000, seed=2):
    rng = np.random.default_rng(seed)
    return dict(v=10 ** rng.uniform(-3.5, 2.5, n), fmin=rng.uniform(1, 12, n),
                h=rng.uniform(0.01, 0.9, n), p0=rng.uniform(0.0, 0.4, n),
                q=np.where(rng.uniform(size=n) < 0.05, 0.0, 10 ** rng.uniform(-5, -0.5, n)))


def test_compiled_stick_time_equals_the_interpreted_loop():
    """20 000 random rows (all three regimes): same regimes, times to 10·RTOL."""
    r = _rows()
    args = (r["v"], r["fmin"], r["h"], r["p0"], r["q"])
    t_py, regime_py = stick_rows(*args, compiled=False)
    t, regime = stick_rows(*args, compiled=True)
    assert hasattr(loops().stick, "py_func"), "Numba did not compile the loops"
    mismatch = np.flatnonzero(regime != regime_py)
    assert mismatch.size == 0, f"{mismatch.size} regimes differ, first row {mismatch[:1]}"
    assert len(set(regime.tolist())) == 3, "the sample should hold all three regimes"
    ok = regime_py == Regime.STICK_SLIP
    miss = np.max(np.abs(t[ok] / t_py[ok] - 1))
    assert miss < 10 * SOLVER_RTOL, f"stick time off by {miss:.1e} relative (RTOL {SOLVER_RTOL})"
    assert np.all(t[~ok] == 0.0) and np.all(t_py[~ok] == 0.0)


def test_compiled_peak_time_equals_the_interpreted_loop():
    r = _rows(seed=3)
    args = (r["v"], r["h"], r["p0"], r["q"])
    t_py = peak_rows(*args, compiled=False)
    t = peak_rows(*args, compiled=True)
    miss = np.max(np.abs(np.log(t / t_py)))
    assert miss < 1e-10, f"t_peak off by {miss:.1e} in ln t"


def test_compiled_peak_slopes_equal_the_interpreted_loop():
    """g′, g″ at t_peak and their partial derivatives: Numba's loop is Python's to
    1e-12 of each row's scale (the rows of the t_peak check; 2 000 of them)."""
    r = {k: a[:2000] for k, a in _rows(seed=3).items()}
    args = (r["v"], r["h"], r["p0"], r["q"])
    slow = peak_slope_rows(*args, compiled=False)
    fast = peak_slope_rows(*args, compiled=True)
    for name, a, b in zip(("g′", "g″", "g‴", "jacobian"), slow[1:], fast[1:], strict=True):
        scale = np.maximum(np.abs(a), np.abs(a).max(axis=tuple(range(a.ndim - 1))) * 1e-3)
        miss = np.max(np.abs(a - b) / np.where(scale > 0, scale, 1.0))
        assert miss < 1e-12, f"{name} of the compiled loop off by {miss:.1e}"


@pytest.mark.parametrize("runner", ["compiled", "interpreted"])
def test_loop_log_exprel_is_the_array_function_at_its_guards(runner):
    """The loops evaluate special.log_exprel_formula, the array function's formula: read
    through the stick loop's start t0 = (wH·exprel(x) − F_min)/(kV) with no iteration
    (x = 2 p_s0 H/R = p_s0 for H = R/2, q_s = 0, kV = 1 N/s), exprel at 0, the series
    switch, the expm1 cap and −1e4 agrees with the array function to a few ulp of its
    log."""
    from janssen.models import special

    z = np.array([0.0, 1e-300, -special.SERIES_BELOW, np.nextafter(special.SERIES_BELOW, 0),
                  special.SERIES_BELOW, 1.0, -3.0, 300.0, special.EXPM1_CAP - 10, -1e4])
    h, weight, f_min = R / 2.0, PAPER.weight_per_height_N_m, 1e-300
    v = 1e6 / K_N_M
    log_expected = np.log(weight * h) + special.log_exprel(z)
    built = loops(compiled=runner == "compiled")
    t0 = np.array([built.stick(np.array([v]), np.array([f_min]), np.array([h]),
                               np.array([zi]), np.array([0.0]), np.array([K_N_M]), R, weight,
                               1e300, 0, 1e-13)[0][0] for zi in z])
    miss = np.abs(t0 / np.exp(log_expected) - 1) / np.maximum(1.0, np.abs(log_expected))
    assert np.all(miss < 8 * np.finfo(float).eps), \
        f"{runner} loop exprel off by {miss.max():.1e} (per unit of log) at z = {z[miss.argmax()]}"


# ---------------------------------------------------------------------------
# the loops' on-disk cache (models/kernel_cache.py)
# ---------------------------------------------------------------------------


def test_kernel_cache_key_changes_with_every_source_the_loops_run(tmp_path):
    """One changed byte in stick_loops.py, special.py or friction.py gives another key
    (so another cache directory: stale machine code is never loaded)."""
    import shutil
    from pathlib import Path

    from janssen.models import kernel_cache

    here = Path(kernel_cache.__file__).parent
    for name in kernel_cache.SOURCES:
        shutil.copy(here / name, tmp_path / name)
    base = kernel_cache.source_key(tmp_path)
    assert base == kernel_cache.source_key(), "the key of identical sources differs"
    for name in kernel_cache.SOURCES:
        original = (tmp_path / name).read_bytes()
        (tmp_path / name).write_bytes(original + b"\n")
        assert kernel_cache.source_key(tmp_path) != base, f"an edit of {name} kept the key"
        (tmp_path / name).write_bytes(original)


_CACHE_PROBE = """
import json, os, sys
import numpy as np
from janssen.models.stick import peak_slope_rows, stick_rows
from janssen.models.stick_loops import loops
rng = np.random.default_rng(4)
v, fmin, h = 10 ** rng.uniform(-3, 1, 500), rng.uniform(2, 9, 500), rng.uniform(0.02, 0.3, 500)
p0, q = rng.uniform(0.1, 0.2, 500), 10 ** rng.uniform(-4, -1.5, 500)
t, regime = stick_rows(v, fmin, h, p0, q, compiled=True)
slopes = peak_slope_rows(v, h, p0, q, compiled=True)
np.save(sys.argv[1], np.concatenate([t, regime.astype(float)] + [np.ravel(a) for a in slopes]))
built = loops()
print(json.dumps({"dir": os.environ.get("NUMBA_CACHE_DIR"), "stats": {
    name: [sum(getattr(built, name).stats.cache_hits.values()),
           sum(getattr(built, name).stats.cache_misses.values())] for name in built._fields}}))
"""


def _probe(tmp_path, name, env):
    out = tmp_path / f"{name}.npy"
    proc = subprocess.run([sys.executable, "-c", _CACHE_PROBE, str(out)], env=env, check=True,
                          capture_output=True, text=True, timeout=600)
    return np.load(out), json.loads(proc.stdout.splitlines()[-1])


def _environment(**variables):
    env = {k: v for k, v in os.environ.items()
           if k not in ("NUMBA_CACHE_DIR", "JANSSEN_KERNEL_CACHE")}
    return {**env, **variables}


def test_kernel_cache_second_process_loads_every_loop(tmp_path):
    """Numba's public cache (``cache=True``) serves the loops across processes: the first
    process compiles every entry point (a miss each) and writes the cache under
    JANSSEN_CACHE_DIR (NUMBA_CACHE_DIR set by janssen, not inside the repository), the
    second loads every one (a hit each, no miss, nothing new written), and both give
    bit-identical stick times, regimes and peak slopes on 500 rows. (The closures of
    the old build_loops never hit Numba's cache: their key held the pickle of cells
    with a fresh id in every process.)"""
    from janssen.models import kernel_cache, stick_loops

    env = _environment(JANSSEN_CACHE_DIR=str(tmp_path / "cache"))
    cold, cold_info = _probe(tmp_path, "cold", env)
    cold_files = sorted(p.name for p in (tmp_path / "cache").rglob("*"))
    warm, warm_info = _probe(tmp_path, "warm", env)
    warm_files = sorted(p.name for p in (tmp_path / "cache").rglob("*"))
    expected = tmp_path / "cache" / f"numba-{kernel_cache.source_key()}"
    assert cold_info["dir"] == str(expected), cold_info
    assert all(s == [0, 1] for s in cold_info["stats"].values()), cold_info["stats"]
    assert all(s == [1, 0] for s in warm_info["stats"].values()), \
        f"the second process compiled (hits, misses): {warm_info['stats']}"
    assert any(f.endswith(".nbc") for f in cold_files), f"nothing cached: {cold_files}"
    assert warm_files == cold_files, f"the warm run wrote {set(warm_files) - set(cold_files)}"
    assert np.array_equal(cold, warm), "cached loops differ from freshly compiled ones"
    here = Path(stick_loops.__file__).parent
    assert not list(here.rglob("*.nbi")), "Numba's cache was written inside the package"


def test_kernel_cache_keeps_the_users_numba_cache_dir_and_can_be_off(tmp_path):
    """A NUMBA_CACHE_DIR set by the user is Numba's cache for the loops too (janssen
    does not replace it); JANSSEN_KERNEL_CACHE=0 caches nothing, and the loops give the
    same bits."""
    own = tmp_path / "users_numba"
    first, info = _probe(tmp_path, "users", _environment(NUMBA_CACHE_DIR=str(own),
                                                         JANSSEN_CACHE_DIR=str(tmp_path / "j")))
    assert info["dir"] == str(own) and list(own.rglob("*.nbc")), info
    assert not (tmp_path / "j").exists(), "janssen's directory made beside the user's"
    off, info = _probe(tmp_path, "off", _environment(JANSSEN_KERNEL_CACHE="0",
                                                     JANSSEN_CACHE_DIR=str(tmp_path / "k")))
    assert all(s == [0, 1] for s in info["stats"].values()), info["stats"]
    assert not (tmp_path / "k").exists() and np.array_equal(first, off)
