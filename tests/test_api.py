"""The public Python API (``janssen.load``, ``fit``, ``gap``, ``design``, ``events``,
``simulate``, ``check``): the command line's numbers from plain arguments, and a light
``import janssen``.

Each function is held to the subcommand it wraps, run in a subprocess with the
same options: the same JSON numbers, the same rows. The fits are small (one
chain of 20-80 draws, ~1 min in all on two loaded cores); the whole gap analysis
through the API is a slow test (1-4 min).
"""

import json
import subprocess
import sys

import janssen
import numpy as np
import pandas as pd
import pytest
from helpers.paths import REPO
from janssen.inference.errors import InputError

DATA = REPO / "data"
COLUMN = DATA / "column_velocity_rh.csv"


def cli(*args):
    proc = subprocess.run([sys.executable, "-m", "janssen.inference.cli", *map(str, args)],
                          capture_output=True, text=True, cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    return proc


def modules_after(code):
    """The heavy modules loaded after running ``code`` in a fresh interpreter."""
    probe = (f"import sys\n{code}\nprint(' '.join(m for m in ('numpy', 'pandas', 'pymc', "
             "'pytensor') if m in sys.modules))")
    proc = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                          cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.split()


def test_import_janssen_loads_no_numpy_and_no_pymc():
    assert modules_after("import janssen") == []


def test_load_and_check_load_no_pymc():
    loaded = modules_after(f"import janssen\njanssen.check(janssen.load({str(COLUMN)!r}))")
    assert "pymc" not in loaded and "pytensor" not in loaded, loaded


def test_every_public_name_is_listed_and_resolves():
    assert sorted(janssen.__all__) == sorted(["load", "fit", "gap", "design", "events",
                                              "simulate", "check", "__version__"])
    for name in janssen.__all__:
        assert getattr(janssen, name) is not None, name
        assert name in dir(janssen), name
    with pytest.raises(AttributeError, match="not_a_name"):
        janssen.not_a_name  # noqa: B018 -- an unknown name is an AttributeError


def test_load_one_path_many_and_the_default():
    (one,) = janssen.load(COLUMN)
    assert (one.scene, len(one.frame)) == ("column", len(pd.read_csv(COLUMN, comment="#")))
    kinds = [ds.kind for ds in janssen.load([COLUMN, DATA / "tripod.csv"])]
    assert kinds == ["column", "tripod"], kinds
    (default,) = janssen.load()
    assert default.path.name == "column_height_16um.csv", default.path
    assert janssen.check(one)["files"] == janssen.check([one])["files"]  # one dataset alone


def test_load_takes_a_record_set_up():
    """A record without height, given a normal load and a spring, is a slider on a spring."""
    record = DATA / "real" / "spring_slider_k168_v1100.csv"
    (column,) = janssen.load(record)
    assert column.scene == "stickslip", column.scene
    (ds,) = janssen.load(record, normal_load_N=0.30117, stiffness_N_m=168)
    assert ds.scene == "slider_stickslip", ds.scene
    assert set(ds.frame["stiffness_N_m"]) == {168.0}, set(ds.frame["stiffness_N_m"])


def test_check_is_janssen_check_json():
    paths = [COLUMN, DATA / "tripod.csv"]
    prior = "TruncatedNormal(1.08, 0.1, lower=0)"
    expected = json.loads(cli("check", *paths, "--set", "b=0.012", "--prior", f"K={prior}",
                              "--json").stdout)
    got = janssen.check(paths, fixed={"b": 0.012}, priors={"K": prior})
    assert got == expected


@pytest.fixture(scope="module")
def small_fit(tmp_path_factory):
    """``janssen.fit`` and ``janssen fit --json`` with the same options."""
    options = dict(draws=80, chains=1, seed=5, priors={"K": "TruncatedNormal(1.08, 0.1, lower=0)"},
                   at=[{"velocity_um_s": 16, "rh_pct": 42}])
    result = janssen.fit(COLUMN, **options)
    proc = cli("fit", COLUMN, "--draws", 80, "--chains", 1, "--seed", 5, "--prior",
               "K=TruncatedNormal(1.08, 0.1, lower=0)", "--at", "velocity_um_s=16,rh_pct=42",
               "--json")
    return result, json.loads(proc.stdout)


def test_fit_gives_the_numbers_of_janssen_fit(small_fit):
    result, expected = small_fit
    assert result.tree["posterior"].sizes["draw"] == 80
    assert result.tree["posterior"].sizes["chain"] == 1
    for name, stats in expected["parameters"].items():
        for key in ("mean", "sd", "ci_low", "ci_high"):
            got = result.summary[name][key]
            assert got == pytest.approx(stats[key], rel=1e-9, abs=1e-12), (name, key, got,
                                                                            stats[key])
    (at,) = expected["at"]
    assert result.conditions["at"][0]["p"]["mean"] == pytest.approx(at["p"]["mean"], rel=1e-9)


def test_fit_plot_writes_the_figures_of_fit_out(small_fit, tmp_path):
    result, _ = small_fit
    paths = result.plot(tmp_path / "figures")
    names = sorted(p.name for p in paths)
    assert "column.png" in names and "adequacy.png" in names, names
    assert all(p.stat().st_size > 1000 for p in paths), [(p, p.stat().st_size) for p in paths]


def test_plot_without_the_predictive_groups_says_so():
    result = janssen.fit(COLUMN, draws=20, tune=20, chains=1, predictive=False)
    with pytest.raises(ValueError, match="predictive=True"):
        result.plot("unused")


def test_fit_refuses_bad_input_with_the_command_line_message():
    with pytest.raises(InputError, match="--draws"):
        janssen.fit(COLUMN, draws=0)
    with pytest.raises(InputError, match="unknown parameter"):
        janssen.fit(COLUMN, priors={"not_a_parameter": "Normal(0, 1)"})


def test_events_is_janssen_events(tmp_path):
    trace = DATA / "traces" / "trace_1um_s.csv"
    cli("events", trace, "-o", tmp_path / "cli.csv")
    result = janssen.events(trace, output=tmp_path / "api.csv")
    assert (tmp_path / "api.csv").read_text() == (tmp_path / "cli.csv").read_text()
    again = janssen.events(trace)
    assert result.regime == again.regime == "stick-slip"
    assert again.n_events == len(pd.read_csv(tmp_path / "cli.csv")) > 5
    np.testing.assert_array_equal(again.events["force_max_N"], result.events["force_max_N"])


def test_simulate_is_janssen_simulate(tmp_path):
    design = DATA / "designs" / "column_height_16um.csv"
    settings = {"K": 1.08, "p": 0.1404, "b": 0.012, "c_rh": 0.002663}
    cli("simulate", "column", "--design", design, *[f"--set={k}={v}" for k, v in settings.items()],
        "--noise", 0.005, "--seed", 1, "-o", tmp_path / "sim.csv")
    expected = pd.read_csv(tmp_path / "sim.csv")
    got = janssen.simulate("column", design, params=settings, noise=0.005, seed=1)
    assert list(got.columns) == list(expected.columns)
    np.testing.assert_allclose(got["force_N"], expected["force_N"], rtol=1e-9)


GAP_FILES = [COLUMN, DATA / "slider_rh40.csv", DATA / "tripod.csv", DATA / "static_janssen.csv"]


def test_gap_loads_paths_in_order_and_passes_every_option(monkeypatch):
    """janssen.gap hands run_gap the files loaded as ``janssen gap`` loads them, and
    its options parsed as the command parses them (run_gap itself: tests/inference/gap/)."""
    import janssen.inference.gap as gap_package

    with pytest.raises(InputError, match="first file"):
        janssen.gap(GAP_FILES[1:])
    calls = []
    monkeypatch.setattr(gap_package, "run_gap", lambda datasets, **kw: calls.append(
        (datasets, kw)) or "result")
    assert janssen.gap(GAP_FILES, draws=150, chains=1, seed=2, fixed={"b_slider": 0.027},
                       priors={"K": "TruncatedNormal(1.08, 0.1, lower=0)"},
                       constants={"radius_m": 0.02}) == "result"
    (datasets, kw), = calls
    assert [ds.kind for ds in datasets] == ["column", "slider", "tripod", "static_janssen"]
    assert (kw["draws"], kw["chains"], kw["seed"], kw["fixed"]) == (150, 1, 2,
                                                                   {"b_slider": 0.027})
    assert str(kw["priors"]["K"]) == str(janssen.inference.fitting.parse_priors(
        ["K=TruncatedNormal(1.08, 0.1, lower=0)"])["K"])
    assert kw["constants"].radius_m == 0.02


@pytest.mark.slow
def test_gap_runs_with_a_small_budget():
    """The whole analysis through the API (~1-4 min on two loaded cores)."""
    result = janssen.gap(GAP_FILES, draws=150, chains=1, seed=2)
    assert set(result.fits) == {"shared", "K_moves", "mu_differs"}
    for law, fitted in result.fits.items():
        sizes = fitted.tree["posterior"].sizes
        assert (sizes["chain"], sizes["draw"]) == (1, 150), (law, dict(sizes))
    assert result.verdict and np.isfinite(result.delta_b["mean"]), result.verdict


def test_design_is_janssen_design(tmp_path):
    menu = tmp_path / "menu.csv"
    menu.write_text("scene,velocity_um_s,repeats\nslider,0.01,2\nslider,100,2\n")
    slider = DATA / "slider_rh40.csv"
    options = dict(draws=100, outer=50, seed=4)
    proc = cli("design", slider, "--target", "b_slider", "--menu", menu, "--json",
               *[f"--{k}={v}" for k, v in options.items()])
    want = json.loads(proc.stdout)
    got = janssen.design(slider, target="b_slider", menu=menu, **options)
    assert [c["eig"] for c in got.candidates] == pytest.approx(
        [c["eig"] for c in want["candidates"]], rel=1e-9)
    assert got.recommended[0]["index"] == want["recommended"][0]["index"]
    with pytest.raises(InputError, match="not a parameter"):
        janssen.design(slider, target="beta_s", menu=menu, draws=20)
