"""``janssen simulate`` end to end: exact forward values, noise, bad input, bundled data.

What these tests prove:

- with ``--noise 0`` the command writes the forward values of DESIGN.md §2,
  checked against formulas written out here (the Janssen force
  ``F = ρgπR²H·(e^{εx} − 1)/(εx)``, ``x = 2KµH/R``, the friction laws, and
  for stick-slip ``g(t_stick) = S(t) − F_min − kVt = 0`` at the larger root,
  plus one mpmath root), not taken from the code under test;
- steady rows are written with empty ``force_max_N``/``t_stick_s`` and
  ``regime = steady``;
- noise is reproducible for a seed, differs for another, and has the
  documented size;
- a user's mistake gives exit status 2, one line on stderr, nothing on
  stdout and no output file;
- ``data/make_data.sh`` regenerates every bundled file byte for byte, and
  the bundled parameter values reproduce the published numbers they were
  derived from (data/README.md).

Cost: about 10 s (each command line is a fresh Python process, ~0.5 s).
"""

import csv
import math
import subprocess
import sys

import mpmath
import numpy as np
import pytest
from helpers.paths import REPO
from janssen.inference import cli
from janssen.inference.errors import InputError
from janssen.inference.simulation import (
    PARAMETERS,
    parse_simulation_settings,
    read_design,
    simulate,
    write_simulation,
)

DATA = REPO / "data"

# The paper's set-up, written out here rather than taken from janssen.models.
R = 0.018               # cylinder radius [m]
RHO = 0.625 * 7800.0    # bulk density ν·ρ_bead [kg/m³]
G = 9.81                # [m/s²]
K_PROBE = 40000.0       # force-probe stiffness [N/m]
V_REF, RH_REF = 1.0, 40.0


# ---------------------------------------------------------------------------
# independent references
# ---------------------------------------------------------------------------


def janssen_ref(height_m, p, direction, *, radius=R, rho=RHO):
    """``F_ε = ρgπR²H·(e^{εx} − 1)/(εx)`` with ``x = 2pH/R`` [N], eq. (1)."""
    z = direction * 2.0 * p * height_m / radius
    return rho * G * math.pi * radius**2 * height_m * math.expm1(z) / z


def mu_ref(v, rh, *, mu0, b, c):
    """``µ0 + b·log10(V/V_ref) + c·(RH − RH_ref)``."""
    return mu0 + b * math.log10(v / V_REF) + c * (rh - RH_REF)


def stick_gap_ref(t, *, v, fmin, h, K, mu_s0, beta_s):
    """``g(t) = S(t) − F_min − kVt``, ``S(t) = F₊₁(H; K(µs0 + βs log10 t))`` [N]."""
    strength = janssen_ref(h, K * (mu_s0 + beta_s * math.log10(t)), +1)
    return strength - fmin - K_PROBE * v * 1e-6 * t


# ---------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------


def write_csv(path, header, rows):
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(header)
        w.writerows(rows)
    return path


def read_rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def janssen_cli(*args):
    """Run ``python -m janssen.inference.cli ARGS`` in a fresh process."""
    return subprocess.run([sys.executable, "-m", "janssen.inference.cli", *map(str, args)],
                          capture_output=True, text=True, cwd=REPO, timeout=60)


def simulate_cli(scene, design, out, *settings, noise=0, seed=0):
    sets = [x for s in settings for x in ("--set", s)]
    proc = janssen_cli("simulate", scene, "--design", design, *sets, "--noise", noise,
                       "--seed", seed, "-o", out)
    assert proc.returncode == 0, f"exit {proc.returncode}: {proc.stderr}"
    assert proc.stdout == "", f"simulate printed on stdout: {proc.stdout!r}"
    return read_rows(out)


# ---------------------------------------------------------------------------
# exact forward values
# ---------------------------------------------------------------------------

COLUMN = dict(K=1.08, mu_d_ref=0.11023, b=0.012, c_rh=0.002663)
COLUMN_SETS = [f"{k}={v}" for k, v in COLUMN.items()]


def test_column_noise_free_is_eq1(tmp_path):
    rows = [(h, d, v, rh) for h, d, v, rh in [
        (10, 1, 16, 42), (77, 1, 100, 72), (150, 1, 0.005, 42), (10, -1, 16, 42),
        (77, -1, 1, 40), (500, -1, 30, 60), (1, 1, 1, 40)]]
    design = write_csv(tmp_path / "d.csv", ["height_mm", "direction", "velocity_um_s", "rh_pct"],
                       rows)
    out = simulate_cli("column", design, tmp_path / "o.csv", *COLUMN_SETS)
    for (h, d, v, rh), row in zip(rows, out, strict=True):
        mu = mu_ref(v, rh, mu0=COLUMN["mu_d_ref"], b=COLUMN["b"], c=COLUMN["c_rh"])
        expected = janssen_ref(h * 1e-3, COLUMN["K"] * mu, d)
        got = float(row["force_N"])
        assert got == pytest.approx(expected, rel=1e-9), f"H={h} mm, ε={d}: {got} vs {expected}"
        assert (row["height_mm"], row["direction"]) == (str(h), str(d)), "design not copied"


def test_column_defaults_and_constants(tmp_path):
    """No direction/velocity/rh columns: ε = +1, V = V_ref, RH = RH_ref; --set a constant."""
    design = write_csv(tmp_path / "d.csv", ["height_mm"], [[40], [120]])
    out = simulate_cli("column", design, tmp_path / "o.csv", "K=0.9", "mu_d_ref=0.2",
                       "radius_m=0.025", "compacity=0.6")
    for h, row in zip((40, 120), out, strict=True):
        expected = janssen_ref(h * 1e-3, 0.9 * 0.2, +1, radius=0.025, rho=0.6 * 7800)
        assert float(row["force_N"]) == pytest.approx(expected, rel=1e-9)


def test_slider_noise_free(tmp_path):
    rows = [(0.1, 40), (1, 40), (100, 2), (16, 60)]
    design = write_csv(tmp_path / "d.csv", ["velocity_um_s", "rh_pct"], rows)
    out = simulate_cli("slider", design, tmp_path / "o.csv", "mu_ref_slider=0.092",
                       "b_slider=0.027", "c_rh_slider=0.001")
    for (v, rh), row in zip(rows, out, strict=True):
        expected = mu_ref(v, rh, mu0=0.092, b=0.027, c=0.001)
        assert float(row["mu"]) == pytest.approx(expected, rel=1e-9, abs=1e-12)


STICK = dict(K=1.08, mu_s0=0.125, beta_s=0.018)


def test_stickslip_roots_and_steady_rows(tmp_path):
    rows = [(0.005, 5.73), (1, 6.649), (4, 6.919), (5, 6.964), (50, 7.445), (0.001, 4.0)]
    design = write_csv(tmp_path / "d.csv", ["velocity_um_s", "force_min_N"], rows)
    out = simulate_cli("stickslip", design, tmp_path / "o.csv",
                       *[f"{k}={v}" for k, v in STICK.items()])
    h = 0.077  # the default height
    regimes = [row["regime"] for row in out]
    assert regimes == ["stick-slip"] * 3 + ["steady"] * 2 + ["stick-slip"], regimes
    for (v, fmin), row in zip(rows, out, strict=True):
        gap = lambda t, v=v, fmin=fmin: stick_gap_ref(t, v=v, fmin=fmin, h=h, **STICK)  # noqa: E731
        if row["regime"] == "steady":
            assert row["force_max_N"] == "" and row["t_stick_s"] == "", row
            peak = max(gap(t) for t in np.logspace(-8, 13, 4000))
            assert peak < 0, f"V={v}: steady row, but g reaches {peak} > 0 (a root exists)"
            continue
        t, fmax = float(row["t_stick_s"]), float(row["force_max_N"])
        assert abs(gap(t)) <= 1e-8 * fmax, f"V={v}: g(t_stick={t}) = {gap(t)}"
        assert gap(0.999 * t) > 0 > gap(1.001 * t), f"V={v}: t={t} is not the larger root"
        assert fmax == pytest.approx(fmin + K_PROBE * v * 1e-6 * t, rel=1e-9)


def test_stickslip_against_mpmath_root(tmp_path):
    """One row to high precision: mpmath's root of g, written out in mpmath."""
    design = write_csv(tmp_path / "d.csv", ["velocity_um_s", "force_min_N", "height_mm"],
                       [[0.02, 5.955, 77]])
    (row,) = simulate_cli("stickslip", design, tmp_path / "o.csv",
                          *[f"{k}={v}" for k, v in STICK.items()])
    mp = mpmath.mp
    with mp.workdps(40):
        H, r = mp.mpf("0.077"), mp.mpf("0.018")
        w = mp.mpf("0.625") * 7800 * mp.mpf("9.81") * mp.pi * r**2 * H

        def g(t):
            x = 2 * mp.mpf("1.08") * (mp.mpf("0.125") + mp.mpf("0.018") * mp.log10(t)) * H / r
            return w * mp.expm1(x) / x - mp.mpf("5.955") - 40000 * mp.mpf("0.02") * 1e-6 * t

        root = mp.findroot(g, float(row["t_stick_s"]))
        assert float(row["t_stick_s"]) == pytest.approx(float(root), rel=1e-9)


def test_stickslip_humidity_acts_on_mu_s0_when_c_rh_s_given(tmp_path):
    """µs0's humidity slope is c_rh_s, the model's name (issue 29); the old spelling
    c_rh (the dynamic law's slope) is a one-line usage error that names the new one."""
    design = write_csv(tmp_path / "d.csv", ["velocity_um_s", "force_min_N", "rh_pct"],
                       [[0.1, 6.229, 45]])
    sets = [f"{k}={v}" for k, v in STICK.items()]
    (plain,) = simulate_cli("stickslip", design, tmp_path / "a.csv", *sets)
    (humid,) = simulate_cli("stickslip", design, tmp_path / "b.csv", *sets, "c_rh_s=0.002")
    proc = janssen_cli("simulate", "stickslip", "--design", design,
                       *[x for s in (*sets, "c_rh=0.002") for x in ("--set", s)],
                       "-o", tmp_path / "c.csv")
    assert proc.returncode == 2 and "c_rh_s" in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr
    assert not (tmp_path / "c.csv").exists()
    for row, mu_s0 in ((plain, 0.125), (humid, 0.125 + 0.002 * 5)):
        t = float(row["t_stick_s"])
        g = stick_gap_ref(t, v=0.1, fmin=6.229, h=0.077, K=1.08, mu_s0=mu_s0, beta_s=0.018)
        assert abs(g) < 1e-8 * float(row["force_max_N"]), (mu_s0, g)


def test_slider_stickslip_is_the_lambert_w_root_and_fits_as_a_slider(tmp_path):
    """A slider on a spring: t_stick = −(c/kV) W₋₁(−(kV/c) e^{−A/c}) (c = F_N βs/ln 10,
    A = F_N µs0 − F_min; mpmath, independent of the Newton loop), a steady row above
    the transition, and the file is read back as the slider_stickslip scene."""
    rows = [(100, 0.08, 168, 0.3), (1000, 0.085, 500, 0.3), (100, 0.119, 168, 0.3)]
    design = write_csv(tmp_path / "d.csv",
                       ["velocity_um_s", "force_min_N", "stiffness_N_m", "normal_load_N"], rows)
    out = simulate_cli("slider_stickslip", design, tmp_path / "o.csv", "mu_s0_slider=0.4",
                       "beta_s_slider=0.03")
    assert [r["regime"] for r in out] == ["stick-slip", "stick-slip", "steady"], out
    assert out[2]["force_max_N"] == "" and out[2]["t_stick_s"] == "", out[2]
    with mpmath.workdps(30):
        for (v, fmin, k, fn), row in zip(rows[:2], out, strict=False):
            c = mpmath.mpf(fn) * mpmath.mpf("0.03") / mpmath.log(10)
            rate = mpmath.mpf(k) * mpmath.mpf(v) / 10**6
            a = mpmath.mpf(fn) * mpmath.mpf("0.4") - mpmath.mpf(fmin)
            t = float(-(c / rate) * mpmath.lambertw(-(rate / c) * mpmath.exp(-a / c), -1).real)
            assert float(row["t_stick_s"]) == pytest.approx(t, rel=1e-9), (v, row, t)
            assert float(row["force_max_N"]) == pytest.approx(fmin + k * v * 1e-6 * t, rel=1e-9)
    one_spring = write_csv(tmp_path / "one.csv", ["velocity_um_s", "force_min_N",
                                                  "stiffness_N_m", "normal_load_N"],
                           [(100, 0.08, 168, 0.3), (300, 0.08, 168, 0.3)])
    simulate_cli("slider_stickslip", one_spring, tmp_path / "s.csv", "mu_s0_slider=0.4",
                 "beta_s_slider=0.03")
    from janssen.inference.fitting import load_inputs

    (ds,) = load_inputs([tmp_path / "s.csv"])
    assert ds.kind == "slider_stickslip", ds.kind


def test_static_tripod_and_static_janssen(tmp_path):
    tripod = write_csv(tmp_path / "t.csv", ["trial"], [[1], [2]])
    out = simulate_cli("static", tripod, tmp_path / "to.csv", "mu_s_static=0.17")
    assert all(float(r["tilt_deg"]) == pytest.approx(math.degrees(math.atan(0.17)), rel=1e-9)
               for r in out)
    static = write_csv(tmp_path / "s.csv", ["height_mm", "friction"], [[50, "static"]])
    (row,) = simulate_cli("static", static, tmp_path / "so.csv", "K=1.08", "mu_s_static=0.17")
    assert float(row["force_N"]) == pytest.approx(janssen_ref(0.05, 1.08 * 0.17, -1), rel=1e-9)
    assert row["friction"] == "static"


# ---------------------------------------------------------------------------
# noise
# ---------------------------------------------------------------------------


def test_noise_reproducible_and_of_the_documented_size():
    design = read_design(DATA / "designs" / "column_velocity_rh.csv")
    design = design.loc[design.index.repeat(20)]  # 560 rows
    exact = simulate("column", design, params=COLUMN)["force_N"].to_numpy()
    a = simulate("column", design, params=COLUMN, noise_rel=0.01, seed=3)["force_N"].to_numpy()
    b = simulate("column", design, params=COLUMN, noise_rel=0.01, seed=3)["force_N"].to_numpy()
    c = simulate("column", design, params=COLUMN, noise_rel=0.01, seed=4)["force_N"].to_numpy()
    assert np.array_equal(a, b), "same seed gave different noise"
    assert not np.any(a == c), "another seed gave the same noise"
    log_ratio = np.log(a / exact)
    sd = log_ratio.std(ddof=1)
    assert 0.0088 < sd < 0.0112, f"log-normal sd {sd:.4f}, expected 0.01"
    assert abs(log_ratio.mean()) < 4 * 0.01 / math.sqrt(len(a)), "noise not centred on log F"

    slider = read_design(DATA / "designs" / "slider_rh40.csv")
    slider = slider.loc[slider.index.repeat(30)]
    p = dict(mu_ref_slider=0.092, b_slider=0.027, c_rh_slider=0.0)
    mu0 = simulate("slider", slider, params=p)["mu"].to_numpy()
    mu = simulate("slider", slider, params=p, noise_rel=0.03, seed=1)["mu"].to_numpy()
    sd = ((mu - mu0) / mu0).std(ddof=1)
    assert 0.027 < sd < 0.033, f"slider relative sd {sd:.4f}, expected 0.03 (absolute REL·mu)"


#: The bundled stick-slip design's F_min level (data/make_data.sh).
LEVEL = dict(f_min=6.92, f_min_slope=0.0, sigma_f_min=0.03)


def test_cli_noise_same_seed_same_bytes(tmp_path):
    design = DATA / "designs" / "stickslip.csv"
    sets = [f"{k}={v}" for k, v in {**STICK, **LEVEL}.items()]
    outs = {}
    for name, seed in (("a", 5), ("b", 5), ("c", 6)):
        simulate_cli("stickslip", design, tmp_path / f"{name}.csv", *sets, noise=0.01, seed=seed)
        outs[name] = (tmp_path / f"{name}.csv").read_bytes()
    assert outs["a"] == outs["b"], "same seed, different file"
    assert outs["a"] != outs["c"], "different seed, same file"
    rows = read_rows(tmp_path / "a.csv")
    for row in rows:  # noisy F_max, and the stick time of that F_max
        if row["regime"] == "stick-slip":
            load = K_PROBE * float(row["velocity_um_s"]) * 1e-6 * float(row["t_stick_s"])
            assert float(row["force_max_N"]) == pytest.approx(
                float(row["force_min_N"]) + load, rel=1e-8)
        else:
            assert row["force_max_N"] == row["t_stick_s"] == row["force_min_N"] == ""


def test_stickslip_f_min_level_slope_and_humidity_on_beta_s(tmp_path):
    """A design without force_min_N: the stick time is the root of g at the level
    F_min(V) = f_min + f_min_slope·log10(V) with βs(RH) = βs + c_rh_beta_s·(RH − 40),
    checked against the independent reference g; F_min is written on stick-slip rows
    only (exact with --noise 0 and no sigma_f_min)."""
    rows = [(0.01, 30), (0.1, 45), (1, 60), (100, 45)]
    design = write_csv(tmp_path / "d.csv", ["velocity_um_s", "rh_pct"], rows)
    level = dict(f_min=6.9, f_min_slope=0.2, c_rh_beta_s=0.0004)
    out = simulate_cli("stickslip", design, tmp_path / "o.csv",
                       *[f"{k}={v}" for k, v in {**STICK, **level}.items()])
    assert [r["regime"] for r in out] == ["stick-slip"] * 3 + ["steady"], out
    assert out[-1]["force_min_N"] == "", "a steady row carries no F_min"
    for (v, rh), row in zip(rows[:3], out, strict=False):
        fmin = 6.9 + 0.2 * math.log10(v)
        beta = 0.018 + 0.0004 * (rh - 40)
        assert float(row["force_min_N"]) == pytest.approx(fmin, rel=1e-9), row
        t = float(row["t_stick_s"])
        g = stick_gap_ref(t, v=v, fmin=fmin, h=0.077, K=1.08, mu_s0=0.125, beta_s=beta)
        assert abs(g) < 1e-8 * float(row["force_max_N"]), f"V={v}, RH={rh}: g(t) = {g}"


def test_stickslip_sigma_f_min_is_the_absolute_noise_of_f_min(tmp_path):
    """--set sigma_f_min: the written F_min scatter about the level with that sd [N]
    (a sample sd of 400 rows lies within ±10 % of it), F_max keeps the --noise REL."""
    design = write_csv(tmp_path / "d.csv", ["velocity_um_s"], [[0.1]] * 400)
    out = simulate_cli("stickslip", design, tmp_path / "o.csv",
                       *[f"{k}={v}" for k, v in STICK.items()], "f_min=6.9",
                       "sigma_f_min=0.05", noise=0.01, seed=2)
    fmin = np.array([float(r["force_min_N"]) for r in out])
    sd = fmin.std(ddof=1)
    assert 0.045 < sd < 0.055, f"F_min sd {sd:.4f} N, expected 0.05"
    assert abs(fmin.mean() - 6.9) < 4 * 0.05 / math.sqrt(400), fmin.mean()


def test_stickslip_level_and_design_force_min_are_exclusive(tmp_path):
    design = write_csv(tmp_path / "d.csv", ["velocity_um_s", "force_min_N"], [[0.1, 6.2]])
    proc = janssen_cli("simulate", "stickslip", "--design", design, "--set", "K=1.08",
                       "--set", "mu_s0=0.125", "--set", "beta_s=0.018", "--set", "f_min=6.9",
                       "-o", tmp_path / "o.csv")
    assert proc.returncode == 2 and "give one" in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and not (tmp_path / "o.csv").exists()


# ---------------------------------------------------------------------------
# bad input: exit 2, one line, no output
# ---------------------------------------------------------------------------

GOOD_HEADER = ["height_mm", "direction"]

BAD_CASES = {
    # name: (design text or None for a missing file, scene, settings, words in the message)
    "missing file": (None, "column", COLUMN_SETS[:2], ["file not found"]),
    "missing column": ("direction\n1\n", "column", COLUMN_SETS[:2], ["height_mm", "missing"]),
    "non-numeric": ("height_mm\n10\nabc\n", "column", COLUMN_SETS[:2],
                    ["row 3", "height_mm", "not a number"]),
    "empty cell": ("height_mm,direction\n10,1\n,1\n", "column", COLUMN_SETS[:2],
                   ["row 3", "height_mm", "empty"]),
    "nan": ("height_mm\nnan\n", "column", COLUMN_SETS[:2], ["row 2", "finite"]),
    "zero height": ("height_mm\n10\n20\n0\n", "column", COLUMN_SETS[:2],
                    ["row 4", "height_mm", "positive"]),
    "negative velocity": ("velocity_um_s,force_min_N\n-1,6\n", "stickslip",
                          ["K=1", "mu_s0=0.1", "beta_s=0.01"], ["row 2", "velocity_um_s"]),
    "zero force_min": ("velocity_um_s,force_min_N\n1,0\n", "stickslip",
                       ["K=1", "mu_s0=0.1", "beta_s=0.01"], ["row 2", "force_min_N"]),
    "metres in mm": ("height_mm\n0.077\n", "column", COLUMN_SETS[:2],
                     ["implausibly small", "looks like metres"]),
    "direction 2": ("height_mm,direction\n10,2\n", "column", COLUMN_SETS[:2],
                    ["row 2", "direction", "+1 or -1"]),
    "rh 120": ("height_mm,rh_pct\n10,120\n", "column", COLUMN_SETS, ["row 2", "rh_pct"]),
    "duplicated header": ("height_mm,height_mm\n10,20\n", "column", COLUMN_SETS[:2],
                          ["row 1", "duplicated"]),
    "bars": ("height_mm|direction\n10|1\n", "column", COLUMN_SETS[:2], ["wrong delimiter"]),
    "near-miss name": ("heigth_mm\n10\n", "column", COLUMN_SETS[:2],
                       ["row 1", "did you mean 'height_mm'"]),
    "ragged row": ("height_mm,direction\n10,1\n20\n", "column", COLUMN_SETS[:2],
                   ["row 3", "1 field, the header has 2"]),
    "empty file": ("", "column", COLUMN_SETS[:2], ["empty"]),
    "header only": ("height_mm\n", "column", COLUMN_SETS[:2], ["no data rows"]),
    "output in design": ("height_mm,force_N\n10,1\n", "column", COLUMN_SETS[:2], ["force_N"]),
    "unknown name": ("height_mm\n10\n", "column", ["K=1", "mu_d_ref=0.1", "muu=3"],
                     ["muu", "mu_d_ref", "radius_m"]),
    "missing parameter": ("height_mm,velocity_um_s\n10,1\n", "column", ["K=1", "mu_d_ref=0.1"],
                          ["b=..."]),
    "missing K": ("height_mm\n10\n", "column", ["mu_d_ref=0.1"], ["K=..."]),
    "bad value": ("height_mm\n10\n", "column", ["K=one", "mu_d_ref=0.1"], ["K", "not a number"]),
    "no equals": ("height_mm\n10\n", "column", ["K", "mu_d_ref=0.1"], ["NAME=VALUE"]),
    "bad constant": ("height_mm\n10\n", "column", ["K=1", "mu_d_ref=0.1", "radius_m=-1"],
                     ["radius_m"]),
    "unknown scene": ("height_mm\n10\n", "columns", COLUMN_SETS[:2], ["scene", "slider"]),
    "negative friction": ("height_mm,velocity_um_s\n10,1e-3\n", "column",
                          ["K=1", "mu_d_ref=0.01", "b=0.012"], ["row 2", "not positive"]),
    "negative beta_s": ("velocity_um_s,force_min_N\n1,6\n", "stickslip",
                        ["K=1", "mu_s0=0.1", "beta_s=-0.01"], ["beta_s"]),
}


@pytest.mark.parametrize("case", list(BAD_CASES))
def test_bad_input_exit_2_one_line_no_output(case, tmp_path, capsys):
    text, scene, settings, words = BAD_CASES[case]
    design = tmp_path / "design.csv"
    if text is not None:
        design.write_text(text)
    out = tmp_path / "out.csv"
    argv = ["simulate", scene, "--design", str(design), "-o", str(out)]
    argv += [x for s in settings for x in ("--set", s)]
    status = cli.main(argv)
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert status == 2, f"{case}: exit {status}, stderr {captured.err!r}"
    assert len(lines) == 1, f"{case}: stderr is not one line: {captured.err!r}"
    assert captured.out == "", f"{case}: printed on stdout: {captured.out!r}"
    for word in words:
        assert word in lines[0], f"{case}: {word!r} not in {lines[0]!r}"
    assert list(tmp_path.iterdir()) == ([design] if text is not None else []), \
        f"{case}: files left behind: {sorted(p.name for p in tmp_path.iterdir())}"


def test_bad_input_in_a_subprocess_keeps_an_existing_output(tmp_path):
    """End to end: exit 2, one line, and a previous output file left untouched."""
    design = write_csv(tmp_path / "d.csv", ["height_mm"], [[10], ["x"]])
    out = tmp_path / "o.csv"
    out.write_text("previous\n")
    proc = janssen_cli("simulate", "column", "--design", design, "--set", "K=1",
                       "--set", "mu_d_ref=0.1", "-o", out)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert "d.csv, row 3, column 'height_mm'" in proc.stderr, proc.stderr
    assert proc.stdout == ""
    assert out.read_text() == "previous\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.csv", "o.csv"]


def test_output_folder_missing(tmp_path):
    proc = janssen_cli("simulate", "static", "--design", DATA / "designs" / "tripod.csv",
                       "--set", "mu_s_static=0.17", "-o", tmp_path / "nowhere" / "o.csv")
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr


def test_python_api_errors_are_input_errors():
    design = read_design(DATA / "designs" / "tripod.csv")
    with pytest.raises(InputError, match="mu_s_static"):
        simulate("static", design, params={})
    with pytest.raises(InputError, match="unknown parameter"):
        simulate("static", design, params={"mu_s": 0.17})
    assert set(PARAMETERS) == {"K", "mu_d_ref", "b", "c_rh", "mu_s0", "beta_s", "c_rh_s",
                               "c_rh_beta_s",
                               "f_min", "f_min_slope", "sigma_f_min",
                               "mu_ref_slider", "b_slider", "c_rh_slider", "mu_s_static",
                               "mu_s0_slider", "beta_s_slider", "rho_slider_stickslip"}


# ---------------------------------------------------------------------------
# the bundled datasets
# ---------------------------------------------------------------------------

BUNDLED = sorted(p.name for p in DATA.glob("*.csv"))


def test_make_data_regenerates_bundled_files_byte_for_byte(tmp_path):
    wrapper = tmp_path / "janssen"
    wrapper.write_text(f'#!/bin/sh\nexec "{sys.executable}" -m janssen.inference.cli "$@"\n')
    wrapper.chmod(0o755)
    out = tmp_path / "out"
    out.mkdir()
    proc = subprocess.run(["bash", str(DATA / "make_data.sh")], capture_output=True, text=True,
                          env={"PATH": "/usr/bin:/bin", "OUT": str(out), "JANSSEN": str(wrapper)},
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    made = sorted(p.name for p in out.glob("*.csv"))
    assert made == BUNDLED, f"make_data.sh makes {made}, data/ holds {BUNDLED}"
    for name in made:
        assert (out / name).read_bytes() == (DATA / name).read_bytes(), \
            f"{name}: regenerated file differs from the bundled one"


def test_bundled_parameters_reproduce_the_published_numbers():
    """The derived values of data/README.md (numbers as in data/make_data.sh)."""
    K, mu0, b, c = COLUMN["K"], COLUMN["mu_d_ref"], COLUMN["b"], COLUMN["c_rh"]
    mu16 = mu_ref(16, 42, mu0=mu0, b=b, c=c)
    assert mu16 == pytest.approx(0.130, abs=1e-5), f"µd(16 µm/s, 42 %) = {mu16}"
    rise = (janssen_ref(0.077, K * mu_ref(100, 72, mu0=mu0, b=b, c=c), 1)
            / janssen_ref(0.077, K * mu_ref(100, 53, mu0=mu0, b=b, c=c), 1))
    assert rise == pytest.approx(1.35, abs=1e-3), f"F(72 %)/F(53 %) at 100 µm/s = {rise}"
    # The slider agrees with the column at 16 µm/s, RH 40 %, the dry files at 16 µm/s too.
    at16 = mu_ref(16, 40, mu0=mu0, b=b, c=c)
    for mu_16, what in ((mu_ref(16, 40, mu0=0.09216, b=0.027, c=0), "slider RH 40"),
                        (mu_ref(16, 40, mu0=0.09578, b=0.024, c=0), "slider dry"),
                        (mu_ref(16, 40, mu0=0.11143, b=0.011, c=0), "column dry")):
        assert mu_16 == pytest.approx(at16, abs=1e-5), f"{what}: µ(16 µm/s) = {mu_16}"
    # Stick-slip up to 3 µm/s, steady from 4 µm/s: the regime is drawn (data/README.md:
    # a cycle sticks with probability 0.66 at 4 µm/s, 0.29 at 5), and both 4 µm/s rows
    # drew steady, as the README says; stick times from 5.5 s (3 µm/s) to 2.1e4 s.
    rows = read_rows(DATA / "stickslip.csv")
    slow = {float(r["velocity_um_s"]) for r in rows if r["regime"] == "stick-slip"}
    fast = {float(r["velocity_um_s"]) for r in rows if r["regime"] == "steady"}
    assert max(slow) == 3 and min(fast) == 4, (sorted(slow), sorted(fast))
    times = [float(r["t_stick_s"]) for r in rows if r["t_stick_s"]]
    assert min(times) < 6 and max(times) > 2e4, (min(times), max(times))
    assert all(float(r["force_max_N"]) > float(r["force_min_N"]) for r in rows
               if r["force_max_N"])


# ------------------------------------------------- one reader, one set of rules

@pytest.mark.parametrize(("velocity", "accepted"), [(1e-5, False), (5e-3, True), (1e4, True),
                                                    (2e5, False)])
def test_design_plausibility_is_the_loaders(tmp_path, velocity, accepted):
    """A velocity the loader refuses as a unit mistake, the design reader refuses
    too (they used to disagree: 1e-6–1e6 µm/s against 1e-4–1e5)."""
    from janssen.inference.loading import load_dataset

    data = tmp_path / "slider.csv"
    data.write_text(f"velocity_um_s,mu\n{velocity:g},0.1\n")
    design = tmp_path / "design.csv"
    design.write_text(f"velocity_um_s\n{velocity:g}\n")
    outcomes = []
    for run in (lambda: load_dataset(data),
                lambda: simulate("slider", read_design(design),
                                 params={"mu_ref_slider": 0.1, "b_slider": 0.01})):
        try:
            run()
            outcomes.append(True)
        except InputError:
            outcomes.append(False)
    assert outcomes == [accepted, accepted], f"V={velocity:g}: loader, design = {outcomes}"


def test_a_design_in_metres_simulates_as_the_design_in_millimetres(tmp_path):
    """One table of units for every file: ``height_m`` in a design is height_mm × 1000
    as in a measurement (it was refused: "did you mean 'height_mm'?"), a 9 m column
    included; the two designs write the same bytes, under the column's own name."""
    metres, millimetres = tmp_path / "design_m.csv", tmp_path / "design_mm.csv"
    metres.write_text("height_m,direction\n0.02,1\n0.077,-1\n9,-1\n")
    millimetres.write_text("height_mm,direction\n20,1\n77,-1\n9000,-1\n")
    outputs, summaries = {}, {}
    for design in (metres, millimetres):
        out = tmp_path / f"out_{design.stem}.csv"
        summaries[design.stem] = write_simulation("column", design, out,
                                                  settings=COLUMN_SETS[:2], noise=0.01, seed=5)
        outputs[design.stem] = out.read_bytes()
    assert "height_m read as height_mm (x 1000)" in summaries["design_m"], summaries
    assert outputs["design_m"] == outputs["design_mm"], outputs
    rows = read_rows(tmp_path / "out_design_m.csv")
    assert [r["height_mm"] for r in rows] == ["20", "77", "9000"], rows
    # the 9 m column (x = 2pH/R ≈ 119, saturated at ρgπR²λ): eq. 1 within its 1 % noise
    exact = float(janssen_ref(9.0, COLUMN["K"] * COLUMN["mu_d_ref"], -1))
    assert abs(float(rows[2]["force_N"]) / exact - 1) < 0.05, (rows[2], exact)


def test_a_design_height_out_of_bounds_names_its_unit_and_the_plausible_others(tmp_path):
    design = tmp_path / "design.csv"
    design.write_text("height_m\n0.1\n90\n")
    with pytest.raises(InputError) as err:
        simulate("column", read_design(design), params=COLUMN)
    message = str(err.value)
    assert "row 3" in message and "'height_m'" in message, message
    assert "height 90 m is implausibly large (over 50 m" in message, message
    assert "centimetres (900 mm as height_cm) or millimetres (90 mm as height_mm)" \
        in message, message


def test_a_column_pushed_up_beyond_the_largest_float_is_refused_not_left_empty(tmp_path):
    """ε = +1 at 50 m: x = 2pH/R = 780, F = W·exprel(x) > 1e308 N; it was written as an
    empty force_N cell."""
    design = tmp_path / "design.csv"
    design.write_text("height_m,direction\n9,1\n50,1\n50,-1\n")
    with pytest.raises(InputError) as err:
        simulate("column", read_design(design), params={"K": 1.08, "mu_d_ref": 0.13})
    message = str(err.value)
    assert "row 3" in message and "x = 2·K·µ·H/R = 780" in message and "overflows" in message, \
        message


def test_a_european_design_is_read(tmp_path):
    """';' with decimal commas: the cells are read as the numbers they mean."""
    design = tmp_path / "design.csv"
    design.write_text("height_mm;direction;velocity_um_s\n77,5;1;16\n")
    frame = read_design(design)
    assert frame["height_mm"].tolist() == ["77.5"], frame


def test_set_product_in_simulate(tmp_path):
    """``--set p=...`` means K·mu_d_ref in simulate as in fit: with K=1.08,
    p=0.14 gives the forces of mu_d_ref = 0.14/1.08; p with mu_d_ref is refused."""
    from janssen.inference.errors import UsageError

    params, _ = parse_simulation_settings(["K=1.08", "p=0.14"])
    assert params == {"K": 1.08, "mu_d_ref": pytest.approx(0.14 / 1.08, rel=1e-15)}
    with pytest.raises(UsageError, match="give one"):
        parse_simulation_settings(["K=1.08", "p=0.14", "mu_d_ref=0.13"])
    with pytest.raises(UsageError, match="needs --set K"):
        parse_simulation_settings(["p=0.14"])
