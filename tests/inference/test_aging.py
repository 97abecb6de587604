"""The transition velocity V_c, all draws at once, against SciPy's ``brentq`` per draw
(inference/aging.py, :func:`~janssen.inference.aging.transition_velocity`).

``transition_velocity`` runs a safeguarded Newton iteration on ``log10 V`` over every
draw together; the reference here is the plain scalar root search a reader would write:
``brentq`` on ``G(log10 V) = max_t g`` of one draw at a time, through the same forward
function (:func:`~janssen.models.solve_peak_gap`), to 1e-14 in ``log10 V``. They agree
to 1e-10 relative

- on draws spread about the bundled truth of each stick-slip file (its search interval:
  the file's velocities widened by :data:`VC_SEARCH_DECADES`, its median F_min), with
  laws of F_min rising, flat and falling with V (a falling one breaks the convexity
  Newton's step relies on: the bracket must carry it);
- with V_c a hair inside either end of the interval (1e-9 relative);

and draws whose interval holds no transition (sticking or sliding at both ends) are
NaN, as the bisection that came before reported them. The mpmath tangency and the
regimes on either side are in ``test_conditions.py``. Cost: about 2 s.
"""

import math

import numpy as np
import pandas as pd
import pytest
from janssen.data import path as data_path
from janssen.inference.aging import VC_SEARCH_DECADES, transition_velocity
from janssen.models import PAPER
from janssen.models.friction import force_min_level
from janssen.models.stick import solve_peak_gap
from scipy.optimize import brentq

#: The bundled truth (data/make_data.sh): K µs0 = 1.08 × 0.125, K βs = 1.08 × 0.018.
P_S0, Q_S = 1.08 * 0.125, 1.08 * 0.018
#: Agreement asked of the vectorised search and the scalar reference (relative in V).
RTOL = 1e-10


def peak_gap(v, *, level, slope, height_m, p_s0, q_s):
    """``G = max_t g`` [N] of one draw at ``v`` [µm/s], its F_min a law in log10 V."""
    f_min = force_min_level(v, f_min=level, f_min_slope=slope, constants=PAPER)
    return float(solve_peak_gap(velocity_um_s=v, force_min_N=f_min, height_m=height_m,
                                p_s0=p_s0, q_s=q_s, constants=PAPER)[1])


def brentq_v_c(lo, hi, **draw):
    """The reference: ``V_c`` [µm/s] of one draw by ``brentq`` in log10 V, NaN where
    ``G`` has one sign at both ends (sticking at ``hi``, ``G > 0``, counts as no root
    as in :func:`transition_velocity`)."""
    a, b = math.log10(lo), math.log10(hi)
    ga, gb = peak_gap(lo, **draw), peak_gap(hi, **draw)
    if not (ga > 0 and not gb > 0):
        return math.nan
    root = brentq(lambda x: peak_gap(10.0**x, **draw), a, b, xtol=1e-14, rtol=1e-15,
                  maxiter=500)
    return 10.0**root


def vectorised(lo, hi, *, level, slope, height_m, p_s0, q_s):
    """:func:`transition_velocity` of the draws, F_min the fitted law as the fit gives it."""
    def law(v):
        return force_min_level(v, f_min=level, f_min_slope=slope, constants=PAPER)

    return transition_velocity(p_s0=p_s0, q_s=q_s, height_m=height_m, force_min_N=law,
                               force_min_slope_N=slope, lo_um_s=lo, hi_um_s=hi,
                               constants=PAPER)


def draws_about_the_truth(level):
    """Draws on a grid about the truth: K·µs0 wide enough that V_c leaves the interval
    on both sides, K·βs halved and 1.5×, F_min(V) falling, flat and rising."""
    p, q, s = np.meshgrid(np.linspace(0.02, 0.22, 21), Q_S * np.array([0.5, 1.0, 1.5]),
                          np.array([-0.05, 0.0, 0.05]), indexing="ij")
    n = p.size
    return {"p_s0": p.ravel(), "q_s": q.ravel(), "slope": s.ravel(), "level": np.full(n, level)}


@pytest.mark.parametrize("name", ["stickslip.csv", "stickslip_transition.csv",
                                  "stickslip_humidity.csv"])
def test_v_c_equals_brentq_per_draw_on_the_bundled_files(name):
    frame = pd.read_csv(data_path(name))
    v = frame["velocity_um_s"].to_numpy(float)
    lo, hi = v.min() / 10**VC_SEARCH_DECADES, v.max() * 10**VC_SEARCH_DECADES
    height = float(frame["height_mm"].mean()) * 1e-3
    draws = draws_about_the_truth(float(frame["force_min_N"].median()))
    got = vectorised(lo, hi, height_m=height, **draws)
    ref = np.array([brentq_v_c(lo, hi, height_m=height,
                               **{k: float(x[i]) for k, x in draws.items()})
                    for i in range(got.size)])
    differ = np.flatnonzero(np.isnan(got) != np.isnan(ref))
    assert not differ.size, f"{name}: NaN here or in brentq, not both, at draws {differ}"
    found = np.isfinite(ref)
    # the grid holds both kinds: transitions inside the interval and draws without one
    assert 0.2 < found.mean() < 0.9, f"{name}: {found.mean():.0%} of the grid bracketed"
    err = np.max(np.abs(got[found] / ref[found] - 1))
    assert err < RTOL, f"{name}: V_c differs from brentq by {err:.2e} relative"


@pytest.mark.parametrize("end", ["lo", "hi"])
def test_v_c_a_hair_inside_either_end_of_the_interval(end):
    draw = {"level": 6.92, "slope": 0.0, "height_m": 0.077, "p_s0": P_S0, "q_s": Q_S}
    v_c = brentq_v_c(1e-4, 1e4, **draw)
    lo, hi = (v_c * (1 - 1e-9), v_c * 1e3) if end == "lo" else (v_c * 1e-3, v_c * (1 + 1e-9))
    got = vectorised(lo, hi, **{k: np.array([x]) for k, x in draw.items()})[0]
    assert abs(got / v_c - 1) < RTOL, f"V_c {got} against brentq {v_c} ({end} end)"


@pytest.mark.parametrize("p_s0, why", [(0.5, "sticks at both ends"),
                                       (0.02, "slides at both ends")])
def test_no_transition_in_the_interval_is_nan(p_s0, why):
    draw = {"level": np.array([6.92]), "slope": np.array([0.0]), "height_m": 0.077,
            "p_s0": np.array([p_s0]), "q_s": np.array([Q_S])}
    got = vectorised(1e-3, 1e3, **draw)[0]
    assert np.isnan(got), f"K·µs0 = {p_s0} ({why}): V_c = {got}, expected NaN"
    lo_gap = peak_gap(1e-3, **{k: float(np.ravel(x)[0]) for k, x in draw.items()})
    assert (lo_gap > 0) == (why == "sticks at both ends"), lo_gap
