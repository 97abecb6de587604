"""The menu: read through the project's reader, refused in one line, and the default one.

Bad menus name the file, row and column and exit 2 before any fit; the default
menu spans the apparatus' ranges (5 nm/s–100 µm/s, RH 10–80 %, heights up to the
fitted column's) for the fitted scenes, a slider and a wall normal-stress sensor.
End to end: ``janssen design`` on the bundled slider file with a small menu (one
subprocess, a 2 × 200-draw fit, ~10 s) prints the JSON of DESIGN.md §7 and writes
design.csv and design.png.
"""

import json
import subprocess
import sys

import pytest
from helpers.paths import REPO
from janssen.inference.design.draws import Block
from janssen.inference.design.menu import default_menu, read_menu
from janssen.inference.errors import InputError

GOOD = ("scene,velocity_um_s,rh_pct,height_mm,sensor_height_mm,direction,repeats,cost_h\n"
        "slider,0.01,30,,,,2,\n"
        "wall_stress,1,40,77,20,1,3,4.5\n"
        "static_janssen,,,150,,-1,1,\n"
        "tripod,,,,,,5,\n")


def _menu(tmp_path, text, name="menu.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_a_good_menu_reads_in_order_with_its_cells(tmp_path):
    menu = read_menu(_menu(tmp_path, GOOD))
    assert [c["scene"] for c in menu] == ["slider", "wall_stress", "static_janssen", "tripod"]
    assert menu[0] == {"scene": "slider", "velocity_um_s": 0.01, "rh_pct": 30.0, "repeats": 2}
    assert menu[1]["cost_h"] == 4.5 and menu[1]["sensor_height_mm"] == 20.0
    assert menu[3] == {"scene": "tripod", "repeats": 5}


def test_a_menu_in_another_unit_and_with_decimal_commas(tmp_path):
    text = "scene;velocity_nm_s;repeats\nslider;5,5;1\n"
    menu = read_menu(_menu(tmp_path, text))
    assert menu[0]["velocity_um_s"] == pytest.approx(0.0055)


@pytest.mark.parametrize("text, says", [
    ("velocity_um_s,repeats\n1,1\n", "needs a 'scene' column"),
    ("scene,velocity_um_s\nslide,1\n", "unknown scene 'slide'"),
    ("scene,velocity_um_s,height_mm\nslider,1,77\n", "does not read height_mm"),
    ("scene,rh_pct\nslider,40\n", "needs velocity_um_s"),
    ("scene,velocity_um_s,repeats\nslider,1,1.5\n", "positive integer"),
    ("scene,velocity_um_s,repeats\nslider,1,0\n", "positive integer"),
    ("scene,velocity_um_s,cost_h\nslider,1,-2\n", "cost_h must be >= 0"),
    ("scene,velocity_um_s,sensor_height_mm,height_mm\nwall_stress,1,90,77\n",
     "not inside the column"),
    ("scene,velocty_um_s\nslider,1\n", "did you mean 'velocity_um_s'"),
    ("scene,velocity_um_s\nslider,-1\n", "velocity_um_s"),
    ("scene,velocity_um_s,direction\ncolumn,1,2\n", "direction"),
    ("scene,velocity_um_s,notes\nslider,1,x\n", "no menu scene reads"),
])
def test_a_bad_menu_is_one_line_naming_what_is_wrong(tmp_path, text, says):
    with pytest.raises(InputError, match=says) as err:
        read_menu(_menu(tmp_path, text))
    assert "\n" not in str(err.value)


def test_the_default_menu_spans_the_apparatus_and_the_fitted_column():
    block = Block(values={"K": [1.0, 1.1]}, reference={"column": {"rh_pct": 42.0}},
                  data_conditions={"column": {"height_mm": [10.0, 77.0]},
                                   "static_janssen": {"height_mm": [10.0, 150.0]}})
    menu = default_menu(block, ["column", "static_janssen", "tripod"])
    scenes = {c["scene"] for c in menu}
    assert scenes == {"column", "slider", "wall_stress", "static_janssen", "tripod"}
    v = [c["velocity_um_s"] for c in menu if "velocity_um_s" in c]
    assert min(v) == 0.005 and max(v) == 100.0
    rh = [c["rh_pct"] for c in menu if "rh_pct" in c]
    assert min(rh) == 10.0 and max(rh) == 80.0
    assert {c["height_mm"] for c in menu if c["scene"] == "column"} == {77.0}
    assert max(c["height_mm"] for c in menu if c["scene"] == "static_janssen") == 150.0
    walls = [c for c in menu if c["scene"] == "wall_stress"]
    assert all(0 < c["sensor_height_mm"] < c["height_mm"] for c in walls)


def janssen(*args):
    return subprocess.run([sys.executable, "-m", "janssen.inference.cli", *map(str, args)],
                          capture_output=True, text=True, cwd=REPO)


def test_janssen_design_end_to_end(tmp_path):
    menu = _menu(tmp_path, "scene,velocity_um_s,rh_pct,sensor_height_mm,repeats\n"
                           "slider,0.005,40,,2\nslider,1,40,,2\nslider,100,40,,2\n"
                           "wall_stress,1,40,30,1\n")
    out = tmp_path / "out"
    proc = janssen("design", REPO / "data" / "slider_rh40.csv", "--target", "b_slider",
                   "--menu", menu, "--draws", 200, "--outer", 100, "--json", "--out", out)
    assert proc.returncode == 0, proc.stderr
    payload = json.loads(proc.stdout)
    assert {"target", "method", "candidates", "recommended", "timing"} <= payload.keys()
    cands = payload["candidates"]
    assert [c["conditions"]["velocity_um_s"] for c in cands] == [0.005, 1, 100, 1]
    for c in cands:
        assert {"conditions", "eig", "eig_se", "cost_h", "eig_per_h", "rank", "sd_now",
                "sd_expected"} <= c.keys()
    assert sorted(c["rank"] for c in cands) == [1, 2, 3, 4]
    # the slider's b: the far extrapolation (5 nm/s) tells more than V_ref, where the
    # level alone is measured; a wall-stress sensor says nothing of a slider's b
    assert cands[0]["eig"] > cands[1]["eig"] + 2 * (cands[0]["eig_se"] + cands[1]["eig_se"])
    assert abs(cands[3]["eig"]) < 3 * cands[3]["eig_se"] + 0.01
    assert "wall_stress" in " ".join(payload["notes"])
    assert {p.name for p in out.iterdir()} == {"design.csv", "design.json", "design.png"}


def test_a_bad_menu_exits_2_before_fitting(tmp_path):
    menu = _menu(tmp_path, "scene,velocity_um_s\nslider,0\n")
    proc = janssen("design", REPO / "data" / "slider_rh40.csv", "--target", "b_slider",
                   "--menu", menu)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.count("\n") == 1 and "menu.csv" in proc.stderr, proc.stderr


@pytest.mark.parametrize("target, says", [("beta_s", "not a parameter of this model"),
                                          ("kappa", "needs column and slider data")])
def test_a_target_the_model_cannot_hold_is_refused_before_fitting(target, says):
    from janssen.inference.design import run_design
    from janssen.inference.fitting import load_inputs

    with pytest.raises(InputError, match=says):
        run_design(load_inputs([REPO / "data" / "column_velocity_rh.csv"]), target=target)


def test_design_reads_a_record_with_the_set_up_and_priors_fit_takes(tmp_path):
    """``--set`` declares a stick-slip table without its spring's columns a slider on a
    spring (as for ``janssen fit``), so its ``mu_s0_slider`` is a target; ``--prior``
    reaches today's fit. Without the set-up the table is a column's and the target is
    refused before fitting."""
    import pandas as pd

    frame = pd.read_csv(REPO / "data" / "slider_stickslip.csv")
    table = tmp_path / "cycles.csv"
    frame.drop(columns=["stiffness_N_m", "normal_load_N"]).to_csv(table, index=False)
    menu = _menu(tmp_path, "scene,velocity_um_s,rh_pct,repeats\nslider,1,40,2\n")
    refused = janssen("design", table, "--target", "mu_s0_slider", "--menu", menu)
    assert refused.returncode == 2 and refused.stderr.count("\n") == 1, refused.stderr
    assert "not a parameter of this model" in refused.stderr
    # a prior ten times narrower than the fit's posterior sd of ~0.004 (0.3 truth)
    proc = janssen("design", table, "--target", "mu_s0_slider", "--menu", menu,
                   "--set", "stiffness_N_m=168", "--set", "normal_load_N=0.3",
                   "--prior", "mu_s0_slider=TruncatedNormal(0.31, 0.0004, lower=0)", "--draws", 200,
                   "--outer", 50, "--json")
    assert proc.returncode == 0, proc.stderr
    payload = json.loads(proc.stdout)
    assert payload["target"] == "mu_s0_slider"
    today = payload["today"]
    assert abs(today["mean"] - 0.31) < 0.002 and today["sd"] < 0.0006, today
