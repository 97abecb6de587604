"""Simulated force-probe records: the raw trace of Fig. 1a of the paper.

A piston driven at velocity ``V`` through a probe of stiffness ``k`` loads the
column at the rate ``kV``. Below the transition velocity the record is a
sawtooth (stick-slip, DESIGN.md §2, equations (2)–(3) of Ovarlez, Kolb &
Clément): after a slip the force is ``F_min``; it rises as ``F_min + kV t``
while the column sticks and ages; when the load meets the column strength
``S(t) = F₊₁(H; K µs(t))`` the column slips and the force drops, within
``slip_duration_s``, to the next ``F_min``. Each cycle's ``F_min`` is drawn
from ``N(force_min_N, force_min_sd_N)`` and its stick time is the root of
``g(t) = S(t) − F_min − kV t`` (:func:`~janssen.models.stick.solve_stick_time`),
so the slip amplitudes are a narrow Gaussian, as in the paper. Above the
transition (``g < 0`` for all ``t``) the record is steady sliding at the force
``steady_force_N`` the caller supplies (the dynamic Janssen force).

What the instrument adds: white Gaussian noise of ``noise_sd_N``, a slow
linear drift ``drift_N_per_s · t`` (probe offset), an optional start-up
transient (the force ramps from 0 to the first peak in ``startup_s`` seconds
before the first slip: slack take-up, not a stick cycle) and irregular
sampling (``jitter``).

The noise-free force is piecewise linear between knots (cycle start, slip
onset, ...), so the whole record is one :func:`numpy.interp` call; only the
cycles are built in a (batched, vectorised) loop, never the samples.
"""

from typing import NamedTuple

import numpy as np
import pandas as pd

from .constants import PAPER, Constants
from .stick import Regime, solve_slider_stick_time, solve_stick_time

__all__ = ["SimulatedTrace", "simulate_trace", "TRUE_EVENT_COLUMNS"]

#: Columns of the true event table: the first seven of the detector's
#: (:func:`janssen.inference.events.find_events` adds its loading-line ends).
TRUE_EVENT_COLUMNS = ["t_slip_s", "force_max_N", "force_min_N", "force_start_N", "t_stick_s",
                 "loading_slope_N_s", "amplitude_N"]


class SimulatedTrace(NamedTuple):
    """Result of :func:`simulate_trace`.

    Attributes
    ----------
    trace : DataFrame
        The record, columns ``time_s`` and ``force_N``.
    events : DataFrame
        The true slips completed within the record, one row each, columns
        :data:`TRUE_EVENT_COLUMNS`: slip onset time, the force just before
        (``F_max``) and after (``F_min``) the slip, the force the loading
        started from (``force_start_N``, the previous ``F_min``), the stick
        time, the loading slope ``kV`` and the amplitude ``F_max − F_min``.
        Forces are physical (without drift and noise). The start-up slip,
        if any, has ``force_start_N = 0``, ``t_stick_s = NaN`` and the ramp's
        slope. Empty for a steady record.
    regime : str
        ``"stick-slip"`` or ``"steady"``.
    """

    trace: pd.DataFrame
    events: pd.DataFrame
    regime: str


def simulate_trace(*, velocity_um_s, duration_s, sample_rate_hz, force_min_N, height_m=None,
                   p_s0=None, q_s=None, mu_s0=None, beta_s=None, force_min_sd_N=0.0,
                   noise_sd_N=0.003, drift_N_per_s=0.0,
                   startup_s=0.0, startup_peak_N=None, steady_force_N=None, jitter=0.0,
                   slip_duration_s=0.005, seed, constants: Constants = PAPER) -> SimulatedTrace:
    """Simulate a force-probe record at one driving velocity.

    Parameters
    ----------
    velocity_um_s : float
        Driving velocity ``V`` [µm/s]; the loading slope is ``kV``.
    duration_s : float
        Length of the record [s]; samples at ``0, 1/rate, ... ≤ duration``.
    sample_rate_hz : float
        Nominal sampling rate [Hz].
    height_m : float
        Column height ``H`` [m].
    p_s0, q_s : float
        ``K µs0`` and ``K βs`` of the strength ``S(t)`` (DESIGN.md §2).
    mu_s0, beta_s : float
        Instead of ``height_m``, ``p_s0`` and ``q_s``: a single slider on a spring,
        of strength ``F_N (µs0 + βs log10 t)`` with ``F_N = constants.normal_load_N``
        and the spring ``k = constants.stiffness_N_m``
        (:func:`~janssen.models.stick.solve_slider_stick_time`).
    force_min_N : float
        Mean force after a slip [N].
    force_min_sd_N : float
        Standard deviation of ``F_min`` between cycles [N] (drawn per cycle).
    noise_sd_N : float
        Standard deviation of the white measurement noise [N].
    drift_N_per_s : float
        Slope of a linear drift added to the record [N/s].
    startup_s : float
        Duration of the start-up ramp from 0 N to the first peak [s]; 0 means
        the record starts just after a slip, at the first ``F_min``.
    startup_peak_N : float, optional
        Force of the first (start-up) peak [N]; by default the ``F_max`` of a
        cycle started from ``force_min_N``.
    steady_force_N : float, optional
        Mean force of steady sliding [N]; required when ``V`` is above the
        stick-slip transition.
    jitter : float
        Irregular sampling: each sample time is moved by a uniform fraction
        in ``(−jitter/2, jitter/2)`` of the nominal interval; ``0 ≤ jitter < 1``
        keeps the times strictly increasing.
    slip_duration_s : float
        Duration of the drop from ``F_max`` to ``F_min`` [s].
    seed : int or numpy.random.Generator
        Random seed (``F_min`` draws, noise, jitter), for reproducibility.
    constants : Constants
        Geometry and the probe stiffness ``k``.

    Returns
    -------
    SimulatedTrace
        The record, its true slips and its regime.

    Raises
    ------
    ValueError
        For a non-physical argument, a steady record without
        ``steady_force_N``, a column that never slips (``α ≥ 1``), or an
        ``F_min`` draw for which a cycle would not stick.
    """
    if not (duration_s > 0 and sample_rate_hz > 0 and velocity_um_s > 0):
        raise ValueError("simulate_trace: duration, sample rate and velocity must be positive")
    if not 0 <= jitter < 1:
        raise ValueError("simulate_trace: jitter must be in [0, 1)")
    if min(noise_sd_N, force_min_sd_N, startup_s, slip_duration_s) < 0:
        raise ValueError("simulate_trace: standard deviations and durations must be >= 0")
    rng = np.random.default_rng(seed)
    load_rate = constants.stiffness_N_m * velocity_um_s * 1e-6
    if mu_s0 is not None:
        if beta_s is None or any(a is not None for a in (height_m, p_s0, q_s)):
            raise ValueError("simulate_trace: give mu_s0 and beta_s (a slider) or height_m, "
                             "p_s0 and q_s (a column), not both")

        def physics(force_min):
            return solve_slider_stick_time(
                velocity_um_s=velocity_um_s, force_min_N=force_min,
                stiffness_N_m=constants.stiffness_N_m,
                normal_load_N=constants.normal_load_N, mu_s0=mu_s0, beta_s=beta_s)
    else:
        def physics(force_min):
            return solve_stick_time(velocity_um_s=velocity_um_s, force_min_N=force_min,
                                    height_m=height_m, p_s0=p_s0, q_s=q_s,
                                    constants=constants)

    mean_cycle = physics(force_min_N)
    regime = Regime(int(mean_cycle.regime))
    if regime == Regime.NEVER_SLIPS:
        raise ValueError("simulate_trace: the column never slips (alpha >= 1 or t_stick > horizon)")

    if regime == Regime.STEADY:
        if steady_force_N is None:
            raise ValueError(f"simulate_trace: V = {velocity_um_s} um/s is above the stick-slip "
                             "transition; pass steady_force_N")
        knots_t, knots_f = ([0.0, startup_s], [0.0, steady_force_N]) if startup_s > 0 else \
            ([0.0], [steady_force_N])
        true = pd.DataFrame({c: np.empty(0) for c in TRUE_EVENT_COLUMNS})
        name = "steady"
    else:
        peak0 = float(mean_cycle.force_max_N) if startup_peak_N is None else startup_peak_N
        knots_t, knots_f, true = _stick_slip_knots(
            rng, duration_s, startup_s, peak0, load_rate, slip_duration_s,
            force_min_N, force_min_sd_N, physics)
        name = "stick-slip"

    time = _sample_times(rng, duration_s, sample_rate_hz, jitter)
    force = np.interp(time, knots_t, knots_f) + drift_N_per_s * time
    if noise_sd_N > 0:
        force = force + rng.normal(0.0, noise_sd_N, time.size)
    complete = true["t_slip_s"].to_numpy() + slip_duration_s <= time[-1]
    events = true[complete].reset_index(drop=True)
    return SimulatedTrace(pd.DataFrame({"time_s": time, "force_N": force}), events, name)


def _sample_times(rng, duration_s, rate_hz, jitter):
    """Nominal grid ``i / rate`` in ``[0, duration]``, optionally jittered."""
    n = int(np.floor(duration_s * rate_hz + 1e-9)) + 1
    time = np.arange(n) / rate_hz
    if jitter > 0:
        time[1:-1] += rng.uniform(-jitter / 2, jitter / 2, n - 2) / rate_hz
    return time


def _stick_slip_knots(rng, duration_s, startup_s, peak0, load_rate, slip_s,
                      force_min_N, force_min_sd_N, physics):
    """Knots of the noise-free sawtooth and the table of its true slips.

    Cycles are drawn in vectorised batches until they cover the record.
    """
    t_first = startup_s + slip_s if startup_s > 0 else 0.0
    f_start, t_stick = np.empty(0), np.empty(0)
    # Draw until the last slip onset lies beyond the record, so that the knots
    # cover every sample.
    while t_first + np.sum(t_stick + slip_s) - slip_s <= duration_s:
        mean_period = float(np.mean(t_stick)) + slip_s if t_stick.size else None
        batch = 16 if mean_period is None else int(duration_s / mean_period) + 2
        fmin = rng.normal(force_min_N, force_min_sd_N, batch) if force_min_sd_N > 0 else \
            np.full(batch, float(force_min_N))
        sol = physics(fmin)
        if np.any(sol.regime != Regime.STICK_SLIP):
            bad = fmin[sol.regime != Regime.STICK_SLIP][0]
            raise ValueError(f"simulate_trace: a cycle drawn with F_min = {bad:.4g} N does not "
                             "stick; lower force_min_sd_N or move away from the transition")
        f_start, t_stick = np.concatenate([f_start, fmin]), np.concatenate([t_stick, sol.t_stick_s])

    f_max = f_start + load_rate * t_stick
    t_start = t_first + np.concatenate([[0.0], np.cumsum(t_stick + slip_s)[:-1]])
    t_slip = t_start + t_stick
    # Knots: (start, F_min_j), (slip onset, F_max_j) for each cycle; the drop is
    # the straight line from a slip onset to the next cycle's start.
    knots_t = np.column_stack([t_start, t_slip]).ravel()
    knots_f = np.column_stack([f_start, f_max]).ravel()
    true = pd.DataFrame({
        "t_slip_s": t_slip[:-1], "force_max_N": f_max[:-1], "force_min_N": f_start[1:],
        "force_start_N": f_start[:-1], "t_stick_s": t_stick[:-1],
        "loading_slope_N_s": np.full(t_stick.size - 1, load_rate),
        "amplitude_N": f_max[:-1] - f_start[1:]})
    if startup_s > 0:
        knots_t = np.concatenate([[0.0, startup_s], knots_t])
        knots_f = np.concatenate([[0.0, peak0], knots_f])
        first = pd.DataFrame({
            "t_slip_s": [startup_s], "force_max_N": [peak0], "force_min_N": [f_start[0]],
            "force_start_N": [0.0], "t_stick_s": [np.nan],
            "loading_slope_N_s": [peak0 / startup_s], "amplitude_N": [peak0 - f_start[0]]})
        true = pd.concat([first, true], ignore_index=True)
    return knots_t, knots_f, true
