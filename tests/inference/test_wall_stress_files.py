"""Wall-stress files: the reader's rules and ``janssen simulate wall_stress`` (DESIGN.md §7).

A good file is named by ``janssen check`` with its scene and parameters; each rule a
file can break is one line on stderr, exit 2, through the command line (in-process,
:func:`janssen.inference.cli.main`). ``simulate --noise 0`` writes the exact forward
value, held here to the slice balance written out by hand (``K·ρ g h·(eˣ − 1)/x``, in
mpmath), not to :func:`janssen.models.janssen.log_wall_stress`. Cost: about a second.
"""

import math

import mpmath
import numpy as np
import pandas as pd
import pytest
from janssen.inference import cli
from janssen.inference.loading import load_dataset
from janssen.models.constants import PAPER

GOOD = ("height_mm,sensor_height_mm,velocity_um_s,direction,rh_pct,wall_stress_Pa\n"
        "77,10,16,1,42,5900\n77,40,16,1,42,2600\n77,70,100,1,42,380\n")


def _write(tmp_path, text, name="wall.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


def _run(capsys, *args):
    status = cli.main([str(a) for a in args])
    return status, capsys.readouterr()


def test_janssen_check_names_the_scene_and_its_parameters(tmp_path, capsys):
    status, out = _run(capsys, "check", _write(tmp_path, GOOD))
    assert status == 0, out.err
    assert "scene wall_stress" in out.out, out.out
    listed = {line.split()[0] for line in out.out.splitlines() if line.startswith("  ")}
    # two velocities: b; one RH: no c_rh
    assert listed == {"K", "mu_d_ref", "b", "sigma_wall_stress"}, out.out


def test_kilopascals_in_the_header_are_converted(tmp_path):
    text = GOOD.replace("wall_stress_Pa", "Wall stress (kPa)").replace(",5900", ",5.9") \
        .replace(",2600", ",2.6").replace(",380", ",0.38")
    data = load_dataset(_write(tmp_path, text))
    np.testing.assert_allclose(data.values("wall_stress_Pa"), [5900, 2600, 380], rtol=1e-12)
    assert data.kind == "wall_stress" and data.values("direction").tolist() == [1, 1, 1]


@pytest.mark.parametrize(("old", "new", "needle"), [
    ("77,40,16", "77,77,16", "row 3, column 'sensor_height_mm': sensor height 77 mm is not "
                             "below the column height 77 mm"),
    ("77,40,16", "77,90,16", "is not below the column height"),
    ("77,40,16", "77,-5,16", "row 3, column 'sensor_height_mm': sensor height -5 mm is below"),
    (",2600", ",-2600", "row 3, column 'wall_stress_Pa': wall stress -2600 Pa is not positive"),
    (",2600", ",0", "wall stress 0 Pa is not positive"),
    # 2.6 kPa written as MPa: 2.6e9 Pa
    (",2600", ",2.6e9", "wall stress 2.6e+09 Pa is implausibly large"),
    # 0.59 kPa written under a Pa header
    (",5900", ",0.59", "wall stress 0.59 Pa is implausibly small (under 1 Pa"),
    ("16,1,42,2600", "16,2,42,2600", "direction 2 is not +1 or -1"),
    ("wall_stress_Pa", "wall_stres_Pa", "did you mean 'wall_stress_Pa'"),
])
def test_each_broken_rule_is_one_line_exit_2(tmp_path, capsys, old, new, needle):
    assert old in GOOD
    status, out = _run(capsys, "check", _write(tmp_path, GOOD.replace(old, new, 1)))
    lines = out.err.strip().splitlines()
    assert status == 2 and len(lines) == 1, out.err
    assert needle in lines[0], lines[0]
    assert "wall.csv" in lines[0], lines[0]


def test_missing_sensor_height_names_the_column(tmp_path, capsys):
    frame = pd.read_csv(_write(tmp_path, GOOD)).drop(columns="sensor_height_mm")
    path = tmp_path / "no_sensor.csv"
    frame.to_csv(path, index=False)
    status, out = _run(capsys, "check", path)
    assert status == 2 and "sensor_height_mm" in out.err and "wall_stress" in out.err, out.err


def _slice_balance(H_m, z_m, K, p, eps):
    """``K·ρ g h·(e^{εx} − 1)/(εx)``, ``x = 2ph/R``, in 40-digit arithmetic [Pa]."""
    mpmath.mp.dps = 40
    h = mpmath.mpf(H_m) - mpmath.mpf(z_m)
    rho_g = mpmath.mpf(PAPER.bulk_density_kg_m3) * mpmath.mpf(PAPER.gravity_m_s2)
    x = eps * 2 * mpmath.mpf(p) * h / mpmath.mpf(PAPER.radius_m)
    return float(K * rho_g * h * (mpmath.expm1(x) / x if x != 0 else 1))


def test_simulate_noise_0_writes_the_exact_forward_values(tmp_path, capsys):
    design = tmp_path / "design.csv"
    design.write_text("height_mm,sensor_height_mm,velocity_um_s,direction,rh_pct\n"
                      "77,0,0.1,1,42\n77,30,16,1,42\n150,100,100,-1,60\n77,76.9,1,1,40\n")
    out = tmp_path / "out.csv"
    status, err = _run(capsys, "simulate", "wall_stress", "--design", design, "--set", "K=1.2",
                       "--set", "mu_d_ref=0.11", "--set", "b=0.012", "--set", "c_rh=0.002",
                       "--noise", "0", "-o", out)
    assert status == 0, err.err
    written = pd.read_csv(out)
    for row in written.itertuples():
        mu = 0.11 + 0.012 * math.log10(row.velocity_um_s) + 0.002 * (row.rh_pct - 40)
        exact = _slice_balance(row.height_mm * 1e-3, row.sensor_height_mm * 1e-3, 1.2,
                               1.2 * mu, row.direction)
        assert row.wall_stress_Pa == pytest.approx(exact, rel=1e-9), row
    # the round trip: the written file is a wall-stress file
    assert load_dataset(out).kind == "wall_stress"


def test_simulate_noise_is_log_normal_and_a_sensor_above_the_column_is_refused(tmp_path,
                                                                                 capsys):
    design = tmp_path / "design.csv"
    rows = "".join("77,30,16,1,42\n" for _ in range(400))
    design.write_text("height_mm,sensor_height_mm,velocity_um_s,direction,rh_pct\n" + rows)
    settings = ["--set", "K=1.08", "--set", "mu_d_ref=0.11", "--set", "b=0.012", "--set",
                "c_rh=0.002"]
    exact, noisy = tmp_path / "exact.csv", tmp_path / "noisy.csv"
    assert _run(capsys, "simulate", "wall_stress", "--design", design, *settings, "--noise",
                "0", "-o", exact)[0] == 0
    assert _run(capsys, "simulate", "wall_stress", "--design", design, *settings, "--noise",
                "0.05", "--seed", "3", "-o", noisy)[0] == 0
    ratio = np.log(pd.read_csv(noisy)["wall_stress_Pa"] / pd.read_csv(exact)["wall_stress_Pa"])
    # 400 draws of N(0, 0.05): the sd within 15 %, the mean within 4 standard errors
    assert abs(ratio.std() / 0.05 - 1) < 0.15 and abs(ratio.mean()) < 4 * 0.05 / 20, \
        (ratio.mean(), ratio.std())
    design.write_text("height_mm,sensor_height_mm\n77,80\n")
    status, out = _run(capsys, "simulate", "wall_stress", "--design", design, *settings[:4],
                       "-o", tmp_path / "bad.csv")
    assert status == 2 and "not below the column height" in out.err, out.err
    assert not (tmp_path / "bad.csv").exists()
