"""A slider's events table (``janssen events``) fits as its record does (issue 29).

``janssen events`` writes, per cycle, ``force_min_N`` just after that cycle's *own* slip
and ``force_start_N`` after the previous one, where the cycle's loading started, with
the ends of its fitted loading line (``force_start_fit_N``, ``force_max_fit_N``). The
slider's likelihood reads the strength at each cycle's stick time ``(F_max − F_min)/(kV)``
with ``F_min`` the loading's start; read from ``force_min_N`` those stick times
correlated 0.43 with the record's ``t_stick_s`` and an aging table fitted to βs 0.006
against 0.03. What these tests prove:

- an events table loads to the very cycles its record does (start and slip from the
  fitted line), its stick times follow ``t_stick_s`` (r > 0.9), and the report says
  which columns it read; a table with ``force_start_N`` only reads that;
- a slider table without a start column says that ``force_min_N`` was taken as the
  start, and the adequacy check ``stick_times`` refuses that reading where the table's
  own ``t_stick_s`` contradicts it;
- (slow) an events table simulated with βs = 0.03, each cycle loading from the previous
  cycle's post-slip force and its own ``force_min_N`` drawn independently, recovers µs0
  and βs (~60 s: NUTS 2 × 300 draws); the real k = 168 record and its events table
  agree within 2 combined sd (~3 min: two default fits).
"""

import json

import numpy as np
import pandas as pd
import pytest
from helpers.paths import REPO
from janssen.inference import cli
from janssen.inference.adequacy import STICK_TIME_MIN_R, stick_time_agreement
from janssen.inference.fitting import load_inputs
from janssen.inference.loading import assumptions
from janssen.inference.simulation import simulate
from janssen.models.scene_stickslip import slider_stick_times

K168 = REPO / "data" / "real" / "spring_slider_k168_v1100.csv"
SETUP = {"stiffness_N_m": 168.0, "normal_load_N": 0.30117}
SET = [f"--set={name}={value}" for name, value in SETUP.items()]
AGING = {"mu_s0_slider": 0.33, "beta_s_slider": 0.03}
TINY = ["--draws", "300", "--tune", "300", "--chains", "2", "--seed", "1"]


@pytest.fixture(scope="module")
def real_events(tmp_path_factory):
    if not K168.exists():
        pytest.skip(f"{K168} not shipped")
    out = tmp_path_factory.mktemp("events") / "k168_events.csv"
    assert cli.main(["events", str(K168), "-o", str(out), "--stiffness-N-m", "168"]) == 0
    return out


def _aging_table(folder, *, n=120, seed=11):
    """An events table of a slider that ages (βs = 0.03): cycle k loads from the force
    after slip k − 1 (``force_start_N``), and its ``force_min_N`` is the force after its
    own slip, drawn independently (U(0.03, 0.08) N), as ``janssen events`` writes them."""
    post = np.random.default_rng(seed).uniform(0.03, 0.08, n + 1)
    design = pd.DataFrame({"velocity_um_s": 100.0, "force_min_N": post[:-1],
                           "stiffness_N_m": 168.0, "normal_load_N": 0.3})
    cycles = simulate("slider_stickslip", design, params=AGING, noise_rel=0.01, seed=5)
    assert (cycles["regime"] == "stick-slip").all(), "every simulated cycle should slip"
    table = pd.DataFrame({"velocity_um_s": 100.0, "cycle": np.arange(1, n + 1),
                          "force_max_N": cycles["force_max_N"], "force_min_N": post[1:],
                          "force_start_N": post[:-1], "t_stick_s": cycles["t_stick_s"]})
    path = folder / "aging_events.csv"
    table.to_csv(path, index=False)
    return path


def test_the_events_table_loads_to_its_records_cycles(real_events):
    """Same cycles, loading start and slip force as the record's own reduction (to the
    CSV's 10 digits), the start and slip read from the fitted loading line."""
    (record,) = load_inputs([K168], setup=SETUP)
    (table,) = load_inputs([real_events], setup=SETUP)
    assert table.kind == record.kind == "slider_stickslip"
    for column in ("cycle", "force_min_N", "force_max_N"):
        a, b = record.frame[column].to_numpy(), table.frame[column].to_numpy()
        assert a.shape == b.shape and np.allclose(a, b, rtol=1e-8, atol=0), (
            f"{column}: table off the record by {np.max(np.abs(a - b)):.2g}")
    said = " ".join(assumptions(table))
    assert "force_start_fit_N" in said and "force_max_fit_N" in said, said
    assert said == " ".join(assumptions(record)), (said, assumptions(record))


def test_the_events_tables_stick_times_follow_its_t_stick_s(real_events):
    """The stick times the likelihood reads the strength at follow the measured ones
    (r 0.93 read as the record is; 0.43 from the force after each cycle's own slip)."""
    (table,) = load_inputs([real_events], setup=SETUP)
    r = np.corrcoef(slider_stick_times(table.frame), table.frame["t_stick_s"])[0, 1]
    assert r > 0.9, f"model stick times correlate {r:.2f} with t_stick_s"
    assert stick_time_agreement(table.frame)["ok"] is True


def test_a_table_with_force_start_only_loads_from_it(tmp_path):
    path = _aging_table(tmp_path)
    (table,) = load_inputs([path], setup=SETUP)
    raw = pd.read_csv(path)
    np.testing.assert_array_equal(table.frame["force_min_N"], raw["force_start_N"])
    np.testing.assert_array_equal(table.frame["force_max_N"], raw["force_max_N"])
    said = " ".join(assumptions(table))
    assert "from force_start_N" in said and "not from the one after its own" in said, said


def test_a_table_without_a_start_says_what_it_took_and_adequacy_refuses_it(tmp_path):
    """Without ``force_start_N`` the table's ``force_min_N`` is taken as the start, the
    report says so, and where that contradicts the table's ``t_stick_s`` (r = 0.06 on
    the aging table, whose force_min_N is the force after the row's own slip) the
    ``stick_times`` check fails."""
    path = _aging_table(tmp_path)
    bare = tmp_path / "no_start.csv"
    pd.read_csv(path).drop(columns="force_start_N").to_csv(bare, index=False)
    (table,) = load_inputs([bare], setup=SETUP)
    said = " ".join(assumptions(table))
    assert "force_min_N taken as the force each cycle's loading started from" in said, said
    check = stick_time_agreement(table.frame)
    assert check["ok"] is False and check["statistic"] < STICK_TIME_MIN_R, check
    (good,) = load_inputs([path], setup=SETUP)
    assert stick_time_agreement(good.frame)["statistic"] > 0.999


def test_a_slip_force_not_above_its_start_is_one_line(tmp_path, capsys):
    path = _aging_table(tmp_path, n=12)
    table = pd.read_csv(path)
    table.loc[3, "force_start_N"] = table.loc[3, "force_max_N"] + 0.01
    table.to_csv(path, index=False)
    status = cli.main(["check", str(path), *SET])
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1, (status, err)
    assert "row 5" in err and "force_max_N" in err and "force_start_N" in err, err


@pytest.mark.slow
def test_an_aging_events_table_recovers_mu_s0_and_beta_s(tmp_path, capsys):
    """Truth µs0 = 0.33, βs = 0.03 (read from force_min_N it fitted to βs 0.0060 ±
    0.0042, µs0 0.3401 ± 0.0020, R-hat 1.05, adequacy calling it a fit)."""
    path = _aging_table(tmp_path)
    status = cli.main(["fit", str(path), "--set=stiffness_N_m=168", "--set=normal_load_N=0.3",
                       *TINY, "--json"])
    out = capsys.readouterr()
    assert status == 0, out.err
    result = json.loads(out.out)
    for name, truth in AGING.items():
        s = result["parameters"][name]
        assert s["ci_low"] <= truth <= s["ci_high"], (
            f"{name}={truth} not in 94% CI [{s['ci_low']:.4f}, {s['ci_high']:.4f}] "
            f"(mean {s['mean']:.4f}, {(s['mean'] - truth) / s['sd']:+.1f} sd)")
    assert result["diagnostics"]["ok"], result["diagnostics"]
    assert result["adequacy"]["ok"], result["adequacy"]["verdict"]


@pytest.mark.slow
def test_the_record_and_its_events_table_fit_alike(real_events, capsys):
    fits = {}
    for name, path in (("record", K168), ("table", real_events)):
        status = cli.main(["fit", str(path), *SET, "--json"])
        out = capsys.readouterr()
        assert status == 0, out.err
        fits[name] = json.loads(out.out)["parameters"]
    for name in ("mu_s0_slider", "beta_s_slider"):
        a, b = fits["record"][name], fits["table"][name]
        z = (a["mean"] - b["mean"]) / np.hypot(a["sd"], b["sd"])
        assert abs(z) <= 2, (f"{name}: record {a['mean']:.4f} ± {a['sd']:.4f}, table "
                             f"{b['mean']:.4f} ± {b['sd']:.4f} ({z:+.1f} combined sd)")
