"""Candidate measurements: new rows simulated from parameter draws, and their likelihood.

Each scene of a menu row is written on the forward functions of :mod:`janssen.models`
(the same physics the fitted models hold, never a second copy):

============== ===================================================== ====================
scene          observation (one per repeat)                          noise
============== ===================================================== ====================
column         ``log F_ε(H; K(V)·µ(V, RH))``, eq. (1),               ``sigma_column``
               :func:`~janssen.models.scenes.column_product`          (on log F)
slider         ``µ_slider(V, RH)``                                   ``sigma_slider·µ``
wall_stress    ``log σ_rr = log K(V)·σ_zz(H − z)``                    ``sigma_wall_stress``
               (:func:`~janssen.models.janssen.log_wall_stress`)      (on log σ_rr)
static_janssen ``log F₋₁(H; K·µs_static)``                           ``sigma_static``
tripod         ``atan(µs_static)`` [deg]                             ``sigma_tilt`` [deg]
stickslip      ``F_max`` of a cycle, or *steady* (eqs. 2–3)          ``sigma_stickslip``
============== ===================================================== ====================

The column's ``K(V)`` and friction law are those of the block's law: ``own`` (the fit's
``b``), ``shared`` and ``K_moves`` (the slider's ``b_slider``; K_moves with ``K(V) =
K_dyn·(V/V_anchor)^κ``), ``mu_differs`` (``b_col``); K is the static one otherwise.

Stick-slip: the generative model of the fitted scene
(:func:`janssen.models.scene_stickslip.column_stickslip`): each cycle's strength is
``S(t) e^ε``, ``ε ~ Normal(0, σ)``, the loading ``F_min(V) + kVt`` starts from the
draw's F_min level and slips at the larger root (:func:`~janssen.models.stick.
solve_stick_time`, the strength scatter as a scaled load); a cycle whose strength
never catches its load is steady. Its likelihood is the scene's: ``log F_max ~
Normal(log S(t), σ)`` at ``t = (F_max − F_min)/(kV)`` times the change of variables
(:func:`~janssen.models.stick.column_log_jacobian`), and ``Φ(ε_min/σ)`` for a steady
cycle (:func:`~janssen.models.stick.solve_strength_margin`). The new rows' F_min
observation is left out (it informs the level, not the target parameters).

Every function here is NumPy, vectorised over the draws.
"""

import math

import numpy as np
from janssen.models.friction import (
    aging_rate_at,
    force_min_at,
    humidity_law_at,
    mu_dynamic_at,
    velocity_decades,
)
from janssen.models.janssen import log_janssen_force, log_wall_stress
from janssen.models.scenes import column_product
from janssen.models.stick import (
    JACOBIAN_FLOOR,
    Regime,
    column_log_jacobian,
    log_strength,
    solve_stick_time,
    solve_strength_margin,
)
from scipy.special import log_ndtr

from .menu import DEFAULT_STICK_HEIGHT_MM

__all__ = ["OBSERVED", "observation_scale", "needed_parameters", "gaussian_prediction",
           "simulate_rows",
           "log_likelihood", "stick_inputs", "DEFAULT_STICK_HEIGHT_MM"]

#: The observed column of each scene, in the units of its files (DESIGN.md §3, §7).
OBSERVED = {"column": "force_N", "static_janssen": "force_N", "wall_stress": "wall_stress_Pa",
            "slider": "mu", "tripod": "tilt_deg", "stickslip": "force_max_N"}


def observation_scale(scene, values):
    """Observations in the units of :data:`OBSERVED` on the scale the likelihoods here
    take: the log of a force or stress, µ, degrees, F_max [N] (NaN: a steady cycle)."""
    values = np.asarray(values, float)
    return np.log(values) if scene in ("column", "static_janssen", "wall_stress") else values


_LAW_SLOPE = {"own": "b", "shared": "b_slider", "K_moves": "b_slider", "mu_differs": "b_col"}
_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)


def _column_names(block) -> list:
    law, v = block.law, block.values
    k = ["K_dyn", "kappa"] if law == "K_moves" else ["K"]
    c_rh = "c_rh_slider" if (law != "own" and "c_rh" not in v and "c_rh_slider" in v) \
        else "c_rh"
    return [*k, "mu_d_ref", _LAW_SLOPE[law], c_rh]


def needed_parameters(scene, block) -> list:
    """Names a candidate of ``scene`` reads from ``block`` (missing ones come from the
    priors, :func:`.draws.complete_block`)."""
    return {
        "column": lambda: [*_column_names(block), "sigma_column"],
        "wall_stress": lambda: [*_column_names(block), "sigma_wall_stress"],
        "slider": lambda: ["mu_ref_slider", "b_slider", "c_rh_slider", "sigma_slider"],
        "static_janssen": lambda: ["K", "mu_s_static", "sigma_static"],
        "tripod": lambda: ["mu_s_static", "sigma_tilt"],
        "stickslip": lambda: ["K", "mu_s0", "beta_s", "c_rh_s", "c_rh_beta_s", "f_min",
                              "f_min_slope", "sigma_stickslip"],
    }[scene]()


def _offsets(cand, block, scene, constants):
    """``(log10(V/V_level), RH − RH_level)`` of a candidate: the level's conditions are
    the block's reference for the scene (:func:`.draws.reference_conditions`)."""
    ref = block.reference.get(scene, {"velocity_um_s": constants.v_ref_um_s,
                                      "rh_pct": constants.rh_ref_pct})
    v = cand.get("velocity_um_s", ref["velocity_um_s"])
    rh = cand.get("rh_pct", ref["rh_pct"])
    return math.log10(v / ref["velocity_um_s"]), rh - ref["rh_pct"]


def _column_p(cand, block, constants):
    """``(K(V), K(V)·µ(V, RH))`` of the column under the block's law."""
    v, law = block.values, block.law
    names = _column_names(block)
    d, d_rh = _offsets(cand, block, "column", constants)
    b, c_rh = v[names[-2]], v[names[-1]]
    if law == "K_moves":
        velocity = cand.get("velocity_um_s", constants.v_ref_um_s)
        k_decades = float(velocity_decades(velocity, constants=constants)) - block.anchor_decades
        k_v = v["K_dyn"] * 10.0 ** (v["kappa"] * k_decades)
        p = column_product(K=v["K_dyn"], mu_ref=v["mu_d_ref"], decades=d, d_rh=d_rh, b=b,
                           c_rh=c_rh, kappa=v["kappa"], k_decades=k_decades)
        return k_v, p
    return v["K"], column_product(K=v["K"], mu_ref=v["mu_d_ref"], decades=d, d_rh=d_rh,
                                  b=b, c_rh=c_rh)


def _height_m(cand):
    return cand.get("height_mm", DEFAULT_STICK_HEIGHT_MM) * 1e-3


def gaussian_prediction(cand, block, constants):
    """``(mean, sd)`` per draw of one observation of a Gaussian scene (not stickslip):
    on log F / log σ_rr for forces and stresses, on µ for the slider, in degrees for
    the tripod."""
    scene, v = cand["scene"], block.values
    if scene == "column":
        _, p = _column_p(cand, block, constants)
        mean = log_janssen_force(_height_m(cand), p=p, direction=cand.get("direction", 1),
                                 constants=constants)
        sd = v["sigma_column"]
    elif scene == "wall_stress":
        k_v, p = _column_p(cand, block, constants)
        height = _height_m(cand)
        mean = log_wall_stress(height, cand.get("sensor_height_mm", 0.5e3 * height) * 1e-3,
                               K=k_v, p=p, direction=cand.get("direction", 1),
                               constants=constants)
        sd = v["sigma_wall_stress"]
    elif scene == "slider":
        d, d_rh = _offsets(cand, block, "slider", constants)
        mean = mu_dynamic_at(d, d_rh, mu_ref=v["mu_ref_slider"], b=v["b_slider"],
                             c_rh=v["c_rh_slider"])
        sd = v["sigma_slider"] * np.abs(mean)
    elif scene == "static_janssen":
        mean = log_janssen_force(_height_m(cand), p=v["K"] * v["mu_s_static"],
                                 direction=cand.get("direction", -1), constants=constants)
        sd = v["sigma_static"]
    elif scene == "tripod":
        mean = np.degrees(np.arctan(v["mu_s_static"]))
        sd = v["sigma_tilt"]
    else:
        raise ValueError(f"no Gaussian observation for scene {scene!r}")
    m = block.size
    return np.broadcast_to(mean, (m,)).astype(float), np.broadcast_to(sd, (m,)).astype(float)


def stick_inputs(cand, block, constants) -> dict:
    """Per-draw arrays of a stick-slip candidate: ``velocity_um_s``, ``force_min_N`` (the
    draw's level at V), ``height_m``, ``p_s0`` = K·µs0(RH), ``q_s`` = K·βs(RH), ``sigma``."""
    v, m = block.values, block.size
    _, d_rh = _offsets(cand, block, "stickslip", constants)
    velocity = cand.get("velocity_um_s", constants.v_ref_um_s)
    d = float(velocity_decades(velocity, constants=constants))
    mu_s0 = humidity_law_at(d_rh, value=v["mu_s0"], c_rh=v["c_rh_s"])
    beta = aging_rate_at(d_rh, value=v["beta_s"], c_rh=v["c_rh_beta_s"])
    # a level at or below 0 (a prior draw's tail) has no loading to start from
    level = np.maximum(force_min_at(d, f_min=v["f_min"], f_min_slope=v["f_min_slope"]), 1e-3)
    full = lambda x: np.broadcast_to(np.asarray(x, float), (m,)).copy()  # noqa: E731
    return {"velocity_um_s": full(velocity), "force_min_N": full(level),
            "height_m": full(_height_m(cand)), "p_s0": full(v["K"] * np.maximum(mu_s0, 1e-6)),
            "q_s": full(v["K"] * beta), "sigma": full(v["sigma_stickslip"])}


def _stick_simulate(inputs, draws, repeats, rng, constants):
    """``F_max`` [N] (NaN where the cycle slides steadily) of ``repeats`` cycles at each of
    the ``draws`` (indices into the inputs' arrays)."""
    take = {k: np.repeat(a[draws], repeats) for k, a in inputs.items()}
    eps = take["sigma"] * rng.standard_normal(take["sigma"].shape)
    shrink = np.exp(-eps)  # S e^ε = F_min + kVt has the roots of S = e^-ε (F_min + kVt)
    sol = solve_stick_time(velocity_um_s=take["velocity_um_s"] * shrink,
                           force_min_N=take["force_min_N"] * shrink,
                           height_m=take["height_m"], p_s0=take["p_s0"], q_s=take["q_s"],
                           constants=constants)
    load_rate = constants.stiffness_N_m * take["velocity_um_s"] * 1e-6
    f_max = np.where(sol.regime == Regime.STICK_SLIP,
                     take["force_min_N"] + load_rate * sol.t_stick_s, np.nan)
    return f_max.reshape(len(draws), repeats)


def _stick_log_likelihood(inputs, y, constants):
    """``Σ_repeats log p(y | θ_m)`` of stick-slip observations ``y`` (N, R) under each draw."""
    fmin, sigma = inputs["force_min_N"], inputs["sigma"]
    load_rate = constants.stiffness_N_m * inputs["velocity_um_s"] * 1e-6
    eps_min = solve_strength_margin(velocity_um_s=inputs["velocity_um_s"], force_min_N=fmin,
                                    height_m=inputs["height_m"], p_s0=inputs["p_s0"],
                                    q_s=inputs["q_s"], constants=constants)
    steady = log_ndtr(eps_min / sigma)                     # (M,)
    total = np.zeros((y.shape[0], fmin.size))
    for r in range(y.shape[1]):
        f_max = y[:, r][:, None]                          # (N, 1)
        sticks = np.isfinite(f_max)
        rise = f_max - fmin[None, :]
        loads = rise > 0
        safe_rise = np.where(loads, rise, 1.0)
        with np.errstate(invalid="ignore", divide="ignore"):
            t = safe_rise / load_rate[None, :]
            at = dict(height_m=inputs["height_m"][None, :], p_s0=inputs["p_s0"][None, :],
                      q_s=inputs["q_s"][None, :], constants=constants)
            z = (np.log(np.where(sticks, f_max, 1.0)) - log_strength(t, **at)) / sigma
            ll = -0.5 * z * z - np.log(sigma) - _HALF_LOG_2PI + column_log_jacobian(
                t, np.where(sticks, f_max, 2.0) / safe_rise, floor=JACOBIAN_FLOOR, **at)
        ll = np.where(loads, ll, -np.inf)
        total += np.where(sticks, ll, steady[None, :])
    return total


def simulate_rows(cand, block, draws, rng, constants) -> np.ndarray:
    """Observations ``(len(draws), repeats)`` of a candidate at the block's ``draws``."""
    repeats = int(cand.get("repeats", 1))
    if cand["scene"] == "stickslip":
        return _stick_simulate(stick_inputs(cand, block, constants), draws, repeats, rng,
                               constants)
    mean, sd = gaussian_prediction(cand, block, constants)
    return mean[draws, None] + sd[draws, None] * rng.standard_normal((len(draws), repeats))


def log_likelihood(cand, block, y, constants) -> np.ndarray:
    """``log p(y_n | θ_m)`` summed over the repeats: ``(N, M)`` for observations ``y``
    (N, R) and the block's M draws."""
    if cand["scene"] == "stickslip":
        return _stick_log_likelihood(stick_inputs(cand, block, constants), y, constants)
    mean, sd = gaussian_prediction(cand, block, constants)
    r = y.shape[1]
    # Σ_r (y_r − µ)² = Σ y² − 2 µ Σ y + R µ²: the N × M matrix without an N × M × R one
    sq = (y * y).sum(1)[:, None] - 2.0 * y.sum(1)[:, None] * mean[None, :] \
        + r * (mean * mean)[None, :]
    return -0.5 * np.maximum(sq, 0.0) / (sd * sd)[None, :] - r * (np.log(sd) + _HALF_LOG_2PI)
