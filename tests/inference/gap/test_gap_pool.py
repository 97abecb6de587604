"""``janssen gap --pool``: levels pooled across runs in every gap law (issue 31).

The motivating case: two column runs and two slider runs whose levels differ by ±5 %
and whose velocity ranges differ (day a slow, day b fast), truth b_col = b_slider =
0.027 (no gap). With one level for every run the offsets leak into the slopes and make
a false gap; pooled, delta_b recovers 0.

Cost: the default tests build models without sampling (about 10 s) and run the command
line once end to end (150 draws, K fixed so that the K-prior sensitivity is skipped:
about 40 s). The slow tests
(``-m slow``) run the gap pooled and unpooled on the motivating case and on runs of one
level: about four minutes.
"""

import json
import math
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from janssen.inference import gap
from janssen.inference.cli import main
from janssen.inference.loading import load_datasets
from janssen.inference.simulation import simulate
from janssen.inference.unconstrained import ravel_draws, ravel_point, value_layout
from janssen.models import PAPER, log_janssen_force
from janssen.models.scenes import build_model

K_TRUE, MU_D_REF, B_TRUE = 1.08, 0.11143, 0.027
MU_SLIDER = 0.09578
#: The runs: (file, velocity range in decades of µm/s, level factor).
COLUMN_RUNS = (("col_a.csv", (0, 1), 0.95), ("col_b.csv", (1, 2), 1.05))
SLIDER_RUNS = (("slider_a.csv", (-1, 0.5), 1.05), ("slider_b.csv", (0.5, 2), 0.95))
POOL = "mu_d_ref,mu_ref_slider"
BUDGET = dict(draws=500, tune=500, chains=2)


def _runs(folder, *, offset=True, seed=1):
    """The four files (truth: no gap, b = 0.027 in column and slider); ``offset`` False
    gives every run the same level."""
    paths = []
    for i, (name, (lo, hi), level) in enumerate(COLUMN_RUNS):
        design = pd.DataFrame({"height_mm": 77.0, "rh_pct": 40.0,
                               "velocity_um_s": np.repeat(np.logspace(lo, hi, 4), 2)})
        frame = simulate("column", design, params={
            "K": K_TRUE, "mu_d_ref": MU_D_REF * (level if offset else 1.0), "b": B_TRUE,
            "c_rh": 0.0}, noise_rel=0.005, seed=seed + i)
        paths.append(folder / name)
        frame.to_csv(paths[-1], index=False)
    for i, (name, (lo, hi), level) in enumerate(SLIDER_RUNS):
        design = pd.DataFrame({"rh_pct": 40.0,
                               "velocity_um_s": np.repeat(np.logspace(lo, hi, 5), 2)})
        frame = simulate("slider", design, params={
            "mu_ref_slider": MU_SLIDER * (level if offset else 1.0), "b_slider": B_TRUE,
            "c_rh_slider": 0.0}, noise_rel=0.03, seed=seed + 10 + i)
        paths.append(folder / name)
        frame.to_csv(paths[-1], index=False)
    return [str(p) for p in paths]


@pytest.fixture(scope="module")
def paths(tmp_path_factory):
    return _runs(tmp_path_factory.mktemp("gap-pool"))


# ---------------------------------------------------------------------------
# the models (no sampling)
# ---------------------------------------------------------------------------


def _value(model, var, point):
    """``var`` (a model variable or graph) at a point of the value variables."""
    graph = model.replace_rvs_by_values([var])[0]
    return model.compile_fn(graph, inputs=model.value_vars, on_unused_input="ignore")(point)


@pytest.mark.parametrize("law", gap.GAP_LAWS)
def test_every_law_holds_one_level_per_run(paths, law):
    spec = build_model(load_datasets(paths), column_law=law, pool=POOL.split(","))
    point = spec.model.initial_point()
    for name in POOL.split(","):
        values = _value(spec.model, spec.model[name], point)
        assert np.shape(values) == (2,), f"{law}: {name} has shape {np.shape(values)}"
        assert f"{name}_pop_mean" in spec.parameters and f"{name}_pop_sd" in spec.parameters
    # (K_moves's scalar p_anchor, the unpooled level, was what it sampled before)
    assert "p_anchor" not in spec.model.named_vars, law


def test_k_moves_pooled_column_reproduces_its_likelihood(paths):
    """The column's log-likelihood of the pooled K_moves model at a point, against the
    law written out: p_r(V) = K_dyn·10^(κ d_a)·(µ_a,r + b_slider·d_a), d_a = log10(V/V_a),
    µ_a,r = µ_ref,r + b_slider·log10(V_a/V_ref), each row with its own run's level."""
    datasets = load_datasets(paths)
    spec = build_model(datasets, column_law="K_moves", pool=POOL.split(","))
    model = spec.model
    point = model.initial_point()
    point["mu_d_ref_run_log"] = np.log([0.09, 0.13])  # the runs far apart
    values = {n: _value(model, model[n], point)
              for n in ("K_dyn", "kappa", "b_slider", "mu_d_ref", "sigma_column")}
    frame = spec.observed["obs_column"]
    v = frame["velocity_um_s"].to_numpy(float)
    a = float(spec.shared["k_anchor_decades"].get_value())
    run = np.repeat([0, 1], [8, 8])
    d_a = np.log10(v) - a
    mu_a = values["mu_d_ref"][run] + values["b_slider"] * a
    p = values["K_dyn"] * 10.0 ** (values["kappa"] * d_a) * (mu_a + values["b_slider"] * d_a)
    mean = log_janssen_force(frame["height_mm"].to_numpy(float) * 1e-3, p=p,
                             direction=frame["direction"].to_numpy(float), constants=PAPER)
    resid = (np.log(frame["force_N"].to_numpy(float)) - mean) / values["sigma_column"]
    expected = np.sum(-0.5 * resid ** 2 - np.log(values["sigma_column"] * math.sqrt(2 * math.pi)))
    got = float(_value(model, model.logp(vars=[model["obs_column"]]), point))
    assert abs(got - expected) < 1e-8 * abs(expected), f"logp {got} against {expected}"


def test_ravel_draws_lays_out_vectors_as_ravel_point(paths):
    spec = build_model(load_datasets(paths), column_law="mu_differs", pool=POOL.split(","))
    layout = value_layout(spec.model)
    point = spec.model.initial_point()
    draws = {name: np.broadcast_to(np.asarray(value, float), (2, 3, *np.shape(value)))
             for name, value in point.items()}
    raveled = ravel_draws(draws, layout, (2, 3))
    assert raveled.shape == (2, 3, ravel_point(point, layout).size)
    assert np.array_equal(raveled[1, 2], ravel_point(point, layout))


@pytest.mark.parametrize("args, message", [
    (["--pool", "b_slider"], "compares slopes shared by every run"),
    (["--pool", "mu_d_ref,kappa"], "compares slopes shared by every run"),
    (["--pool", "K"], "each law would pool another quantity"),
    (["--pool", "K_dyn"], "each law would pool another quantity"),
    (["--pool", "mu_s0"], "not a parameter of the gap models"),
    (["--pool", "mu_d_ref", "--set", "mu_d_ref=0.11"], "a fixed parameter has no runs"),
])
def test_refusals_exit_2_with_one_line(paths, capsys, args, message):
    assert main(["gap", *paths, *args]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and message in err, err


def test_pooling_over_one_run_is_refused(paths, capsys):
    column_a, _, slider_a, slider_b = paths
    assert main(["gap", column_a, slider_a, slider_b, "--pool", "mu_d_ref"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "one run holds it" in err, err


def test_check_lists_the_runs_of_a_gap_shaped_set(paths, capsys):
    assert main(["check", *paths, "--pool", POOL]) == 0
    out = capsys.readouterr().out
    for name in POOL.split(","):
        assert f"pooled: {name} over 2 runs" in out, out


# ---------------------------------------------------------------------------
# the command line end to end
# ---------------------------------------------------------------------------

JANSSEN = [sys.executable, "-m", "janssen.inference.cli"]


@pytest.mark.slow
def test_command_line_json_holds_the_pooling_block(paths, tmp_path):
    out = tmp_path / "gap-out"
    proc = subprocess.run([*JANSSEN, "gap", *paths, "--pool", POOL, "--json", "--draws", "150",
                           "--tune", "150", "--seed", "3", "--set", "K=1.08", "--out", str(out)],
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-2000:]
    # the report gives Pareto k and its refits: ArviZ's high-k warnings stay off stderr
    assert "Warning" not in proc.stderr, proc.stderr[-2000:]
    report = json.loads(proc.stdout)
    pooling = report["pooling"]
    assert pooling["names"] == POOL.split(","), pooling
    assert pooling["parameters"]["mu_d_ref"]["runs"] == paths[:2], pooling["parameters"]
    assert pooling["parameters"]["mu_ref_slider"]["runs"] == paths[2:], pooling["parameters"]
    for law in gap.GAP_LAWS:
        block = pooling["laws"][law]
        assert {"mu_d_ref_pop_mean", "mu_d_ref_pop_sd", "mu_ref_slider_pop_mean",
                "mu_ref_slider_pop_sd"} <= set(block["population"]), (law, block["population"])
        assert set(block["runs"]) == set(paths), (law, block["runs"])
        level = block["runs"][paths[0]]["mu_d_ref"]
        assert 0.05 < level["mean"] < 0.2, (law, level)
    assert "Pooled across runs" in report["verdict"], report["verdict"]
    written = sorted(p.name for p in out.iterdir())
    assert "runs.csv" in written and "mu_velocity.png" in written, written
    runs = pd.read_csv(out / "runs.csv")
    assert set(runs["law"]) == set(gap.GAP_LAWS) and len(runs) == 3 * 4, runs


# ---------------------------------------------------------------------------
# recovery (slow)
# ---------------------------------------------------------------------------


def _gap(paths, pool):
    return gap.run_gap(load_datasets(paths), seed=5, pool=pool, sensitivity=(), anchors=(),
                       ties=(), **BUDGET)


@pytest.mark.slow
def test_pooled_levels_remove_a_false_gap(paths):
    """Truth delta_b = 0. Unpooled, the ±5 % level offsets at disjoint velocity ranges
    bias delta_b (measured: −0.0116 ± 0.0026, a false gap); pooled, its interval covers 0."""
    unpooled, pooled = _gap(paths, ()), _gap(paths, POOL.split(","))
    u, p = unpooled.delta_b, pooled.delta_b
    print(f"delta_b unpooled {u['mean']:+.4f} ± {u['sd']:.4f}, pooled {p['mean']:+.4f} ± "
          f"{p['sd']:.4f} (truth 0)")
    assert u["mean"] / u["sd"] < -3, (f"unpooled delta_b {u['mean']:+.4f} ± {u['sd']:.4f}: "
                                      f"expected the offsets to bias it below 0 by > 3 sd")
    assert p["ci_low"] <= 0 <= p["ci_high"], (
        f"pooled delta_b {p['mean']:+.4f} ± {p['sd']:.4f} [{p['ci_low']:+.4f}, "
        f"{p['ci_high']:+.4f}] misses the truth 0 by {p['mean'] / p['sd']:+.1f} sd")
    assert pooled.findings["status"] == "no gap", pooled.findings
    for name, truth in (("b_slider", B_TRUE), ("b_col", B_TRUE)):
        s = getattr(pooled, name)
        assert abs(s["mean"] - truth) < 3 * s["sd"], (
            f"pooled {name} {s['mean']:.4f} ± {s['sd']:.4f} against {truth}: off by "
            f"{(s['mean'] - truth) / s['sd']:+.1f} sd")
    runs = pooled.pooling["laws"]["mu_differs"]["runs"]
    for (name, _, level), path in zip(COLUMN_RUNS, paths[:2], strict=True):
        s = runs[path]["mu_d_ref"]
        truth = MU_D_REF * level
        # the column's level is K·µ over K's prior: its sd carries K's 5 %
        assert abs(s["mean"] - truth) < 3 * s["sd"], (
            f"{name}: mu_d_ref {s['mean']:.4f} ± {s['sd']:.4f} against {truth:.4f}")


@pytest.mark.slow
def test_identical_levels_pooled_agrees_with_unpooled(tmp_path):
    """Runs of one level: pooling changes delta_b by no more than its Monte Carlo error
    (and a tenth of its sd)."""
    paths = _runs(tmp_path, offset=False, seed=21)
    unpooled, pooled = _gap(paths, ()), _gap(paths, POOL.split(","))
    u, p = unpooled.delta_b, pooled.delta_b
    mcse = math.hypot(u["sd"] / math.sqrt(u["ess_bulk"]), p["sd"] / math.sqrt(p["ess_bulk"]))
    print(f"delta_b unpooled {u['mean']:+.5f} ± {u['sd']:.5f}, pooled {p['mean']:+.5f} ± "
          f"{p['sd']:.5f}, MCSE of the difference {mcse:.5f}")
    assert abs(u["mean"] - p["mean"]) < 4 * mcse + 0.1 * u["sd"], (
        f"pooled delta_b {p['mean']:+.5f} against unpooled {u['mean']:+.5f}: differ by "
        f"{abs(u['mean'] - p['mean']) / mcse:.1f} MCSE")
