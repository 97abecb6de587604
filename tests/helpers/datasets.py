"""Simulated datasets with known truth, shared by the scene and fit tests.

Each maker writes a CSV with :func:`janssen.inference.simulation.simulate`
(the same code path as ``janssen simulate``) and returns its path; the truth
is the module-level dict it used.
"""

import numpy as np
import pandas as pd
from janssen.inference.simulation import simulate

#: The paper's values (DESIGN.md §1), as in data/README.md.
TRUTH = {
    "K": 1.08, "mu_d_ref": 0.11023, "b": 0.012, "c_rh": 0.002663,
    "mu_ref_slider": 0.09216, "b_slider": 0.027, "c_rh_slider": 0.001,
    "mu_s0": 0.125, "beta_s": 0.018, "mu_s_static": 0.17,
}


def write(tmp_path, name, frame) -> str:
    path = tmp_path / name
    frame.to_csv(path, index=False)
    return str(path)


def column_heights(tmp_path, *, noise=0.005, seed=1, name="column.csv", extra=None):
    """Force against height, both directions, one velocity and RH."""
    h = np.tile(np.linspace(10, 150, 15), 2)
    design = pd.DataFrame({"height_mm": h, "direction": np.repeat([1, -1], 15),
                           "velocity_um_s": 16.0, "rh_pct": 42.0})
    params = {k: TRUTH[k] for k in ("K", "mu_d_ref", "b", "c_rh")}
    out = simulate("column", design, params=params, noise_rel=noise, seed=seed)
    if extra:
        out = out.assign(**extra)
    return write(tmp_path, name, out)


def column_velocity(tmp_path, *, noise=0.005, seed=2, name="column_v.csv"):
    """Steady force against velocity at several RH (H = 77 mm)."""
    v = np.logspace(1, 2, 7)
    design = pd.DataFrame([(77.0, vi, rh) for rh in (42, 53, 62, 72) for vi in v],
                          columns=["height_mm", "velocity_um_s", "rh_pct"])
    params = {k: TRUTH[k] for k in ("K", "mu_d_ref", "b", "c_rh")}
    return write(tmp_path, name, simulate("column", design, params=params, noise_rel=noise,
                                          seed=seed))


def slider(tmp_path, *, noise=0.03, seed=4, name="slider.csv", rh=(40.0,)):
    """Slider friction against velocity (0.1 to 100 µm/s) at the given RH."""
    v = np.repeat(np.logspace(-1, 2, 10), 2)
    design = pd.DataFrame([(vi, r) for r in rh for vi in v],
                          columns=["velocity_um_s", "rh_pct"])
    params = {k: TRUTH[k] for k in ("mu_ref_slider", "b_slider", "c_rh_slider")}
    return write(tmp_path, name, simulate("slider", design, params=params, noise_rel=noise,
                                          seed=seed))


def stickslip(tmp_path, *, noise=0.005, seed=5, name="stickslip.csv", velocities=None):
    """F_max against V from 5 nm/s past the transition (~4 µm/s), F_min fixed."""
    v = np.logspace(np.log10(0.005), 1.0, 14) if velocities is None else velocities
    design = pd.DataFrame({"velocity_um_s": v, "force_min_N": 6.9, "height_mm": 77.0})
    params = {k: TRUTH[k] for k in ("K", "mu_s0", "beta_s")}
    return write(tmp_path, name, simulate("stickslip", design, params=params,
                                          noise_rel=noise, seed=seed))


def tripod(tmp_path, *, noise=0.03, seed=7, name="tripod.csv"):
    design = pd.DataFrame({"trial": np.arange(1, 21)})
    return write(tmp_path, name, simulate("static", design, params={
        "mu_s_static": TRUTH["mu_s_static"]}, noise_rel=noise, seed=seed))


def static_janssen(tmp_path, *, noise=0.005, seed=8, name="static_janssen.csv"):
    design = pd.DataFrame({"height_mm": np.linspace(20, 300, 15), "friction": "static"})
    return write(tmp_path, name, simulate("static", design, params={
        "K": TRUTH["K"], "mu_s_static": TRUTH["mu_s_static"]}, noise_rel=noise, seed=seed))


def wall_stress(tmp_path, *, noise=0.02, seed=12, name="wall_stress.csv",
                velocities=(0.1, 1.0, 10.0, 16.0, 100.0)):
    """Wall normal stress at four sensor heights of a 77 mm column pushed up, RH 42 %."""
    design = pd.DataFrame([(77.0, z, v, 1, 42.0) for v in velocities for z in (10, 30, 50, 70)],
                          columns=["height_mm", "sensor_height_mm", "velocity_um_s",
                                   "direction", "rh_pct"])
    params = {k: TRUTH[k] for k in ("K", "mu_d_ref", "b", "c_rh")}
    return write(tmp_path, name, simulate("wall_stress", design, params=params,
                                          noise_rel=noise, seed=seed))
