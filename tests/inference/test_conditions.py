"""Friction values at stated conditions (inference/conditions.py, inference/aging.py,
issue 13).

What is proved here, without sampling (a few seconds; the mpmath references
and the first call of the compiled peak-gap loop cost most of it):

- ``--at`` grammar: single pairs combine (their product), a comma list is one set;
  bad names and values refused;
- each level names the conditions it refers to, and a level whose slope the
  model does not hold is not called ``_ref`` of a reference it never saw;
- µd, p = K·µd and µs(t) at stated conditions equal the paper's numbers for
  the bundled truth (data/README.md), and a condition out of a level's reach
  (no slope to carry it there) is refused, not extrapolated with a zero slope;
- the local aging exponent ``d ln S / d ln t`` against an mpmath ``t S′/S``,
  with its tall-column (→ α) and short-column (→ α/2) edges;
- ``V_c`` against the mpmath tangency (``S − tS′ = F_min``, ``kV_c = S′``), and
  the regimes of the forward solver on either side of it.
"""

import math

import numpy as np
import pandas as pd
import pytest
from helpers.references import StickProblem
from janssen.inference.aging import (
    VC_LABEL,
    derived_quantities,
    local_aging_exponent,
    transition_velocity,
)
from janssen.inference.conditions import (
    check_at,
    describe,
    parameter_conditions,
    parse_at,
    quantities_at,
    report,
    resolve_conditions,
    row_values,
)
from janssen.inference.errors import UsageError
from janssen.inference.summary import draw_summary
from janssen.models import PAPER
from janssen.models.friction import aging_exponent_of_product
from janssen.models.stick import Regime, solve_peak_gap, solve_stick_time

#: The bundled truth (data/README.md): µd(16 µm/s, 42 %) = 0.130005, p = K·µd = 0.14041.
TRUTH = {"K": 1.08, "mu_d_ref": 0.11023, "b": 0.012, "c_rh": 0.002663}
MU_D_16_42 = 0.130005
#: The paper's column (DESIGN.md §1): H = 4.3 R, K µs0 = 1.08 × 0.125, K βs = 1.08 × 0.018.
HEIGHT_M, P_S0, Q_S = 0.077, 1.08 * 0.125, 1.08 * 0.018


def column_rows(velocities, rh):
    frame = pd.DataFrame({"velocity_um_s": velocities, "rh_pct": rh, "height_mm": 77.0,
                          "force_N": 7.0})
    return row_values({"column": frame}, stiffness_N_m=PAPER.stiffness_N_m)


# --- the --at grammar -------------------------------------------------------


def test_each_at_is_one_condition_set():
    assert parse_at(["velocity_um_s=16,rh_pct=42", "velocity_um_s=100"]) == [
        {"velocity_um_s": 16.0, "rh_pct": 42.0}, {"velocity_um_s": 100.0}]


def test_single_pair_ats_combine_into_the_product_of_their_values():
    # DESIGN.md §6's form: one set (16 µm/s, 42 %)
    assert parse_at(["velocity_um_s=16", "rh_pct=42"]) == [
        {"velocity_um_s": 16.0, "rh_pct": 42.0}]
    assert parse_at(["velocity_um_s=16", "velocity_um_s=100", "rh_pct=42"]) == [
        {"velocity_um_s": 16.0, "rh_pct": 42.0}, {"velocity_um_s": 100.0, "rh_pct": 42.0}]
    assert parse_at(["velocity_um_s=16", "velocity_um_s=16.0"]) == [{"velocity_um_s": 16.0}]
    assert parse_at([" rh_pct = 0 "]) == [{"rh_pct": 0.0}]  # dry is a condition too
    assert parse_at([]) == []


@pytest.mark.parametrize("text, needle", [
    ("velocity=16", "unknown condition 'velocity'"),
    ("velocity_um_s=16,velocity_um_s=100", "given twice"),
    ("velocity_um_s=fast", "not a number"),
    ("velocity_um_s=0", "must be a positive number"),
    ("stick_time_s=-1", "must be a positive number"),
    ("velocity_um_s=nan", "must be a positive number"),
    ("rh_pct=101", "rh_pct must be in [0, 100]"),
    ("velocity_um_s", "expected NAME=VALUE"),
    ("velocity_um_s=16,", "expected NAME=VALUE"),
])
def test_bad_conditions_are_refused_with_one_line(text, needle):
    with pytest.raises(UsageError) as err:
        parse_at([text])
    assert needle in str(err.value) and "\n" not in str(err.value)


# --- what each level refers to --------------------------------------------


def test_a_column_at_one_velocity_reports_mu_d_at_the_datas_conditions():
    rows = column_rows([16.0] * 4, [42.0] * 4)
    got = parameter_conditions(["K", "mu_d_ref", "p", "sigma_column"], {"K", "mu_d_ref"},
                               rows, PAPER)
    assert set(got) == {"mu_d_ref", "p"}  # K and the noise have no conditions
    assert got["mu_d_ref"]["reads_as"] == "mu_d"  # not "_ref" of a V_ref it never saw
    assert got["mu_d_ref"]["conditions"] == {"velocity_um_s": 16.0, "rh_pct": 42.0}
    assert got["mu_d_ref"]["source"] == {"velocity_um_s": "data", "rh_pct": "data"}
    assert got["p"]["reads_as"] == "p"
    assert describe(got["mu_d_ref"]["conditions"], got["mu_d_ref"]["source"]) == \
        "V = 16 µm/s, RH = 42 % (the data's)"


def test_held_slopes_put_a_level_at_the_references():
    rows = column_rows([10.0, 100.0], [42.0, 72.0])
    got = parameter_conditions(["mu_d_ref"], {"K", "mu_d_ref", "b", "c_rh"}, rows, PAPER)
    assert got["mu_d_ref"] == {"reads_as": "mu_d_ref",
                               "conditions": {"velocity_um_s": 1.0, "rh_pct": 40.0},
                               "source": {"velocity_um_s": "reference", "rh_pct": "reference"}}
    # Velocity slope held, RH not: µd at V_ref and the data's RH (the name may say _ref).
    rows = column_rows([10.0, 100.0], [42.0, 42.0])
    got = parameter_conditions(["mu_d_ref"], {"mu_d_ref", "b"}, rows, PAPER)["mu_d_ref"]
    assert got["reads_as"] == "mu_d_ref"
    assert got["conditions"] == {"velocity_um_s": 1.0, "rh_pct": 42.0}


def test_mu_s0_without_aging_is_mu_s_at_the_datas_stick_time():
    frame = pd.DataFrame({"velocity_um_s": [1.0, 1.0], "force_min_N": [6.0, 6.0],
                          "force_max_N": [7.0, 7.0], "t_stick_s": [30.0, 30.0],
                          "rh_pct": [45.0, 45.0]})
    rows = row_values({"stickslip": frame}, stiffness_N_m=PAPER.stiffness_N_m)
    got = parameter_conditions(["mu_s0", "p_s0"], {"K", "mu_s0"}, rows, PAPER)
    assert got["mu_s0"]["reads_as"] == "mu_s" and got["p_s0"]["reads_as"] == "p_s"
    assert got["mu_s0"]["conditions"] == {"stick_time_s": 30.0, "rh_pct": 45.0}


def test_stick_times_are_computed_from_the_forces_where_not_given():
    frame = pd.DataFrame({"velocity_um_s": [1.0, 2.0, 3.0], "force_min_N": [6.0, 6.0, 6.0],
                          "force_max_N": [6.4, 6.4, np.nan],
                          "regime": ["stick-slip", "stick-slip", "steady"]})
    t = row_values({"stickslip": frame}, stiffness_N_m=40000.0)["stickslip"]["stick_time_s"]
    # (F_max − F_min)/(kV): 0.4 N / (0.04 N/s) and / (0.08 N/s); the steady row has none.
    np.testing.assert_allclose(t, [10.0, 5.0], rtol=1e-12)


# --- quantities at conditions ------------------------------------------------


def test_mu_d_and_p_at_stated_conditions_are_the_papers_numbers():
    rows = column_rows(np.repeat([10.0, 100.0], 2), [42.0, 72.0] * 2)
    values = {k: np.full(3, v) for k, v in TRUTH.items()}
    got, missing = quantities_at({"velocity_um_s": 16.0, "rh_pct": 42.0}, values, rows, PAPER)
    assert not missing
    assert abs(got["mu_d"][0] - MU_D_16_42) < 1e-6, f"µd(16, 42) = {got['mu_d'][0]}"
    assert abs(got["p"][0] - 1.08 * MU_D_16_42) < 1e-6, f"p(16, 42) = {got['p'][0]}"
    # V_ref and RH_ref give the level itself: the edge where every term of the law is 0.
    got, _ = quantities_at({"velocity_um_s": 1.0, "rh_pct": 40.0}, values, rows, PAPER)
    assert got["mu_d"][0] == TRUTH["mu_d_ref"]


def test_per_draw_quantities_keep_the_product_correlation():
    """p = K·µd per draw: E[K·µd] is not E[K]·E[µd] when K and µd are correlated."""
    rng = np.random.default_rng(0)
    k = rng.normal(1.08, 0.05, 4000)
    values = {"K": k, "mu_d_ref": 0.14 / k}  # the product is sharp, each factor is not
    rows = column_rows([16.0] * 3, [42.0] * 3)
    got, _ = quantities_at({"velocity_um_s": 16.0, "rh_pct": 42.0}, values, rows, PAPER)
    summary = draw_summary(got["p"], 0.94)
    assert summary["sd"] < 1e-12 and abs(summary["mean"] - 0.14) < 1e-12, summary


def test_a_velocity_without_b_is_out_of_reach_not_extrapolated_flat():
    rows = column_rows([16.0] * 3, [42.0] * 3)
    values = {"K": np.ones(2), "mu_d_ref": np.full(2, 0.13)}
    got, missing = quantities_at({"velocity_um_s": 1.0, "rh_pct": 42.0}, values, rows, PAPER)
    assert got == {}
    assert "holds no b" in missing["mu_d"] and "16" in missing["mu_d"], missing
    with pytest.raises(UsageError, match="nothing to report there"):
        check_at([{"velocity_um_s": 1.0}], {"K", "mu_d_ref"}, rows, PAPER)
    check_at([{"velocity_um_s": 16.0}], {"K", "mu_d_ref"}, rows, PAPER)  # the data's: fine


def test_missing_conditions_take_the_datas_median_and_extrapolation_is_noted():
    rows = column_rows([10.0, 20.0, 30.0, 100.0], [42.0, 42.0, 53.0, 72.0])
    conditions, notes = resolve_conditions({"velocity_um_s": 1000.0}, rows)
    assert conditions == {"velocity_um_s": 1000.0, "rh_pct": 47.5}
    assert len(notes) == 1 and "outside the data's 10–100 µm/s" in notes[0], notes
    conditions, notes = resolve_conditions({}, rows)
    assert conditions == {"velocity_um_s": 25.0, "rh_pct": 47.5} and not notes


def test_a_condition_no_quantity_depends_on_is_noted():
    rows = column_rows([16.0] * 3, [42.0] * 3)
    values = {"K": np.ones(2), "mu_d_ref": np.full(2, 0.13)}
    out = report(values=values, names=["K", "mu_d_ref", "p"], held={"K", "mu_d_ref"},
                 rows=rows, stickslip_frame=None, requested=[{"stick_time_s": 10.0}],
                 constants=PAPER, ci_prob=0.94)
    assert out["at"][0]["mu_d"]["mean"] == pytest.approx(0.13)
    assert out["notes"] == ["--at t = 10 s: stick_time_s=10: no quantity of this model "
                            "depends on it"], out["notes"]


def test_mu_s_at_a_stick_time():
    frame = pd.DataFrame({"velocity_um_s": [0.1, 1.0], "force_min_N": 6.0,
                          "force_max_N": 7.0, "t_stick_s": [300.0, 30.0], "rh_pct": 45.0})
    rows = row_values({"stickslip": frame}, stiffness_N_m=PAPER.stiffness_N_m)
    values = {"K": np.full(2, 1.08), "mu_s0": np.full(2, 0.125), "beta_s": np.full(2, 0.018)}
    got, missing = quantities_at({"stick_time_s": 1000.0, "rh_pct": 45.0}, values, rows, PAPER)
    assert not missing
    assert abs(got["mu_s"][0] - (0.125 + 3 * 0.018)) < 1e-15  # three decades of aging
    assert abs(got["p_s"][0] - 1.08 * 0.179) < 1e-15


#: βs = 0.018 at RH_ref = 40 % with a humidity slope of 0.001 per %: the linear law
#: gives βs(RH 0 %) = 0.018 − 0.040 = −0.022, which the model clips to 0
#: (models.friction.aging_rate_at, the stick-slip likelihood's βs(RH)).
BETA_S, C_RH_BETA_S = 0.018, 0.001


def test_mu_s_at_a_humidity_where_the_slope_would_make_aging_negative_has_none():
    frame = pd.DataFrame({"velocity_um_s": [0.1, 1.0], "force_min_N": 6.0,
                          "force_max_N": 7.0, "t_stick_s": [300.0, 30.0],
                          "rh_pct": [10.0, 60.0]})
    rows = row_values({"stickslip": frame}, stiffness_N_m=PAPER.stiffness_N_m)
    values = {"K": np.full(2, 1.08), "mu_s0": np.full(2, 0.125), "beta_s": np.full(2, BETA_S),
              "c_rh_s": np.zeros(2), "c_rh_beta_s": np.full(2, C_RH_BETA_S)}
    got, missing = quantities_at({"stick_time_s": 1000.0, "rh_pct": 0.0}, values, rows, PAPER)
    assert not missing, missing
    # βs(0 %) clipped to 0: µs(1000 s) = µs0, not 0.125 − 3 × 0.022 = 0.059
    assert got["mu_s"][0] == 0.125, got["mu_s"]
    # where the law stays positive it is the linear one: βs(60 %) = 0.038
    got, _ = quantities_at({"stick_time_s": 1000.0, "rh_pct": 60.0}, values, rows, PAPER)
    assert got["mu_s"][0] == pytest.approx(0.125 + 3 * 0.038, rel=1e-14), got["mu_s"]


def test_derived_aging_at_a_dry_rh_is_clipped():
    """At the rows' RH = 0 % the aging rate is clipped: α = 0, not the linear law's −0.18."""
    frame = stickslip_frame().assign(rh_pct=0.0)
    rows = row_values({"stickslip": frame}, stiffness_N_m=PAPER.stiffness_N_m)
    values = {"p_s0": np.full(4, P_S0), "q_s": np.full(4, 1.08 * BETA_S),
              "q_rh_beta_s": np.full(4, 1.08 * C_RH_BETA_S)}
    got = derived_quantities(values, rows, frame, PAPER, 0.94)
    assert got["alpha"]["mean"] == 0.0, got["alpha"]
    assert got["alpha_local"]["mean"] == 0.0, got["alpha_local"]
    # Without aging the strength S(1 s) = 7.06 N does not grow and the load from 6.5 N
    # reaches it at every velocity: the model sticks everywhere, no V_c in any draw.
    assert got["v_c_um_s"]["bracketed"] == 0.0 and got["v_c_um_s"]["mean"] is None, \
        got["v_c_um_s"]


def test_derived_quantities_name_a_dry_rh_of_0():
    """RH = 0 % (a dry run) is a condition, named as any other, not a missing one."""
    frame = stickslip_frame().assign(rh_pct=0.0)
    rows = row_values({"stickslip": frame}, stiffness_N_m=PAPER.stiffness_N_m)
    got = derived_quantities({"p_s0": np.full(4, P_S0), "q_s": np.full(4, Q_S)}, rows, frame,
                             PAPER, 0.94)
    assert got["alpha_local"]["conditions"] == {"height_m": HEIGHT_M, "stick_time_s": 27.5,
                                                "rh_pct": 0.0}, got["alpha_local"]
    assert got["v_c_um_s"]["conditions"] == {"height_m": HEIGHT_M, "rh_pct": 0.0}, \
        got["v_c_um_s"]


# --- the local aging exponent --------------------------------------------------


@pytest.mark.parametrize("t_s", [1.0, 300.0, 3e4])
def test_local_exponent_is_t_dS_dt_over_S(t_s):
    problem = StickProblem(velocity_um_s=1.0, force_min_N=6.0, height_m=HEIGHT_M,
                           p_s0=P_S0, q_s=Q_S)
    s, ds_dt = problem.strength(problem.height * 0 + t_s)
    expected = float(t_s * ds_dt / s)
    p_s = P_S0 + Q_S * math.log10(t_s)
    got = float(local_aging_exponent(height_m=HEIGHT_M, p_s=p_s, q_s=Q_S, constants=PAPER))
    assert abs(got / expected - 1) < 1e-12, f"{got} against mpmath {expected}"


def test_local_exponent_at_the_papers_height_is_about_0_6_alpha():
    """DESIGN.md §1: at H = 4.3 R the local slope is about 1.6× smaller than α."""
    alpha = aging_exponent_of_product(HEIGHT_M, Q_S, PAPER.radius_m)
    local = local_aging_exponent(height_m=HEIGHT_M, p_s=P_S0 + Q_S * math.log10(300.0),
                                 q_s=Q_S, constants=PAPER)
    assert 1.5 < alpha / local < 1.7, f"α/local = {alpha / local:.3f}"


def test_local_exponent_tends_to_alpha_tall_and_to_half_alpha_short():
    # D(x) = 1 − 1/x + … for a tall column (x = 1500), ½ + x/12 + … for a short one.
    for height, limit, tol in ((100.0, 1.0, 1e-3), (1e-9, 0.5, 1e-8)):
        alpha = aging_exponent_of_product(height, Q_S, PAPER.radius_m)
        local = local_aging_exponent(height_m=height, p_s=P_S0, q_s=Q_S, constants=PAPER)
        assert abs(local / alpha - limit) < tol, f"H = {height} m: local/α = {local / alpha}"


# --- V_c ---------------------------------------------------------------------


@pytest.mark.parametrize("force_min_N", [6.0, 6.6])
def test_transition_velocity_is_the_tangency(force_min_N):
    _, v_ref = StickProblem(velocity_um_s=1.0, force_min_N=force_min_N, height_m=HEIGHT_M,
                            p_s0=P_S0, q_s=Q_S).tangency()
    v_c = transition_velocity(p_s0=np.array([P_S0]), q_s=np.array([Q_S]), height_m=HEIGHT_M,
                              force_min_N=force_min_N, lo_um_s=1e-4, hi_um_s=1e4,
                              constants=PAPER)[0]
    assert abs(v_c / float(v_ref) - 1) < 1e-8, f"V_c = {v_c} against mpmath {v_ref}"
    for factor, regime in ((0.99, Regime.STICK_SLIP), (1.01, Regime.STEADY)):
        s = solve_stick_time(velocity_um_s=factor * v_c, force_min_N=force_min_N,
                             height_m=HEIGHT_M, p_s0=P_S0, q_s=Q_S)
        assert Regime(int(s.regime)) == regime, (factor, s)


def test_transition_velocity_with_a_law_of_f_min_and_unbracketed_draws():
    def f_min(v):  # a level rising 0.1 N per decade (the fitted F_min(V) of the model)
        return 6.5 + 0.1 * np.log10(v)

    p_s0 = np.array([P_S0, P_S0, 0.5])  # the last draw sticks at every velocity searched
    v_c = transition_velocity(p_s0=p_s0, q_s=np.full(3, Q_S), height_m=HEIGHT_M,
                              force_min_N=f_min, lo_um_s=1e-3, hi_um_s=1e3, constants=PAPER)
    assert v_c[0] == v_c[1] and np.isnan(v_c[2]), v_c
    _, gap = solve_peak_gap(velocity_um_s=v_c[0], force_min_N=f_min(v_c[0]),
                            height_m=HEIGHT_M, p_s0=P_S0, q_s=Q_S)
    assert abs(gap) < 1e-9, f"max g at V_c = {gap} N"


def stickslip_frame():
    """Stick-slip rows below the transition and steady rows above it (H = 77 mm)."""
    v = np.array([0.1, 0.1, 1.0, 1.0, 10.0, 20.0])
    steady = v > 5
    return pd.DataFrame({"velocity_um_s": v, "force_min_N": [6.0, 6.2, 6.4, 6.6, 6.8, 7.0],
                         "force_max_N": np.where(steady, np.nan, 8.0), "height_mm": 77.0,
                         "regime": np.where(steady, "steady", "stick-slip"),
                         "t_stick_s": np.where(steady, np.nan, [50.0, 50, 5, 5, 0, 0])})


@pytest.mark.parametrize("fitted", [False, True])
def test_v_c_uses_the_fitted_f_min_level_where_the_model_has_one(fitted):
    frame = stickslip_frame()
    rows = row_values({"stickslip": frame}, stiffness_N_m=PAPER.stiffness_N_m)
    values = {"p_s0": np.full(4, P_S0), "q_s": np.full(4, Q_S)}
    if fitted:
        values.update(f_min=np.full(4, 6.5), f_min_slope=np.full(4, 0.1))
    got = derived_quantities(values, rows, frame, PAPER, 0.94)
    law = (lambda v: 6.5 + 0.1 * np.log10(v)) if fitted else 6.5  # 6.5 N: the rows' median
    expected = transition_velocity(p_s0=P_S0, q_s=Q_S, height_m=HEIGHT_M, force_min_N=law,
                                   lo_um_s=1e-3, hi_um_s=2e3, constants=PAPER)
    v_c = got["v_c_um_s"]
    assert v_c["mean"] == pytest.approx(float(expected), rel=1e-12), (v_c, expected)
    assert v_c["label"] == VC_LABEL and v_c["bracketed"] == 1.0
    assert ("fitted level" if fitted else "rows' median, 6.5 N") in v_c["note"], v_c["note"]
    # α and its local exponent at the rows' median stick time (27.5 s), H = 77 mm.
    local = local_aging_exponent(height_m=HEIGHT_M, p_s=P_S0 + Q_S * math.log10(27.5),
                                 q_s=Q_S, constants=PAPER)
    assert got["alpha_local"]["mean"] == pytest.approx(local, rel=1e-12)
    assert got["alpha"]["mean"] == pytest.approx(
        aging_exponent_of_product(HEIGHT_M, Q_S, PAPER.radius_m), rel=1e-12)


def test_no_v_c_without_steady_rows_and_nothing_without_aging():
    frame = stickslip_frame().query("regime == 'stick-slip'")
    rows = row_values({"stickslip": frame}, stiffness_N_m=PAPER.stiffness_N_m)
    got = derived_quantities({"p_s0": np.full(2, P_S0), "q_s": np.full(2, Q_S)}, rows, frame,
                             PAPER, 0.94)
    assert set(got) == {"alpha", "alpha_local"}
    assert derived_quantities({"p_s0": np.full(2, P_S0)}, rows, frame, PAPER, 0.94) == {}


def test_draw_summary_is_the_tables_interval():
    x = np.arange(1.0, 10002.0)
    s = draw_summary(x, 0.94)
    # 3 % and 97 % of 10001 equally spaced draws (linear interpolation, as NumPy's default).
    assert s["mean"] == 5001.0, s
    assert s["ci_low"] == pytest.approx(301.0, rel=1e-12), s
    assert s["ci_high"] == pytest.approx(9701.0, rel=1e-12), s
