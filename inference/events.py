"""Slip events from a raw force-probe record (the ``trace`` scene, DESIGN.md §3).

A stick-slip record (Fig. 1a of Ovarlez, Kolb & Clément) is a sawtooth: the
force rises at ``kV`` while the column sticks and drops abruptly at each slip
from ``F_max`` to ``F_min``. :func:`find_events` reduces a record to one row
per complete stick-slip cycle, or recognises steady sliding and reduces it to
its mean force; ``janssen events`` (:func:`write_events`) runs it on a CSV.

How a slip is found, and why it survives real records (impulsive spikes of
either sign, quantised force, slips that take tens to hundreds of samples,
ringing after a slip, slips of very unequal size, gaps in the time stamps):

1. Rows with a non-finite time or force are missing samples: dropped, which
   leaves a gap in time (so NaN rows and time gaps are one case). A
   *sampling gap* is a time step longer than ``gap_factor`` (2.5) median
   steps, and nothing else: how long a slip takes never makes it a gap.
2. Noise: ``σ_d = 1.4826 · MAD`` of the first differences, the robust sd of a
   one-sample step. The median removes the loading increment ``kV dt`` and a
   drift; the rare slips and spikes do not move a median. ``noise_sd_N =
   σ_d / √2``. The thresholds below use ``scale = max(σ_d, resolution)``,
   where the resolution is the smallest non-zero deviation of a step from
   the median step: for a quantised record (noise below one count) the MAD
   is 0 and one count is the noise scale.
3. Spikes: a running median over ``2·despike_samples + 1`` samples (7) is
   blind to any excursion of at most ``despike_samples`` (3) samples, up or
   down, yet keeps a step edge where it is (a median filter preserves
   monotone edges; :mod:`.despike` computes it in NumPy, exactly as
   ``scipy.ndimage.median_filter`` does, without that module's ~1 s import).
   Slips are found on this spike-free force ``g``. For the
   forces and loading lines, a raw sample is replaced by ``g`` only where it
   departs from ``g`` by more than ``spike_sigma · scale`` (5) plus the
   lag of the median on a ramp (``despike_samples`` median steps), a Hampel
   filter: real samples are kept, spikes are not.
4. Slips: a hysteresis (zig-zag) pass over the turning points of ``g``. A
   slip is a fall from a maximum to the following minimum by more than
   ``h = n_sigma · scale`` (8), with no rise of more than the rise threshold
   in between, however many samples the fall takes: spikes neither make nor
   break a slip, and a slow slip of 200 samples is one slip. ``h`` is about
   twice the largest fall that the noise of ``g`` makes in 10⁶ samples of
   white noise (``2 · 0.47σ · √(2 ln 10⁶) ≈ 3.7 σ_d``), so any slip well above
   the noise is kept. After a fall of ``D`` a rise counts as reloading only
   when it exceeds ``max(h, ring_fraction · D)`` (0.25): the ringing of a
   slip is a damped oscillation whose rebound is a fraction of the drop that
   excited it (a quarter is a damping ratio of 0.4), so it is merged into
   its slip instead of making a slip of its own. The cost, stated: a reload
   of less than a quarter of the previous drop followed by a new slip is
   taken as one slip.
5. Timing: the slip onset is the last sample within ``2 · scale`` of the
   maximum before the fall, the end the first sample within ``2 · scale`` of
   the minimum after it (the rounded top and bottom of a slow slip belong to
   the stick). ``F_max`` is the largest of the ``edge_samples + 1`` (despiked)
   samples ending at the onset, ``F_min`` the smallest of those starting at
   the end. The slip time is the onset and the stick time of a cycle runs
   from the end of the previous slip to this onset. The loading slope is a
   least-squares line over the cycle's despiked samples from the previous
   slip's ``F_min`` sample to this slip's ``F_max`` sample, all cycles at once
   with :func:`numpy.add.reduceat`. Not from the end to the onset: those lie up
   to ``2 · scale`` down the fall, and ``scale`` depends on the sampling rate
   (on the quantised k = 168 record the MAD of the steps is one count at 2 kHz
   and two at 1 kHz and 500 Hz, and the force's own wander on ms scales grows
   the steps' scatter with the interval), so the fall's samples in the fit
   made the median slope 0.1973, 0.1907 and 0.1881 N/s at 2 kHz, 1 kHz and
   500 Hz; between the extremes it is 0.1995, 0.1974 and 0.2010 N/s (the
   median's sd ~0.003 N/s). The onset and end still time the slip: a noisy
   flat top has its largest sample anywhere along it.
6. Only complete cycles are events: loading before the first slip (a start-up
   transient, or a cycle whose start was not recorded) and after the last one
   (a record ending mid-stick) is dropped, as is a final fall whose minimum
   is less than ``level_samples`` (7, the span of the running median)
   samples from the end of the record (its level after the slip is not
   seen). A fall also counts only if the medians of the ``level_samples``
   before its onset and after its end differ by ``h``: two spikes closer
   than the running median's span can leave a remnant a few samples wide
   in ``g``, which this median ignores. A slip with a sampling gap
   between its onset and end is a slip (it ends a cycle) but its ``F_max``
   and timing were not observed: its row and the next one (whose start is
   uncertain) are dropped and counted in ``n_dropped``.
7. Verdict: the record is *clean stick-slip* when the median loading slope
   is within ``STIFFNESS_TOLERANCE`` (15 %) of ``kV``: a sticking slider
   loads the spring at exactly ``kV`` (creep takes a few per cent), so a
   slope far from it means the slider moves between slips (an oscillation
   near the inertial regime) or ``k`` is wrong. The summary says so
   (``clean_stick_slip``, ``verdict``) instead of reporting clean cycles.
   Without a velocity nothing of this step can be said (``clean_stick_slip``
   None); steps 1–6 do not use V, so the events are those found with it.

Biases to know: the local extremes of noisy samples put ``F_max`` about one
noise sd high and ``F_min`` about one low (``edge_samples = 3``); on a sharp
corner of a noise-free record the Hampel filter may lower ``F_max`` by up to
``despike_samples · kV dt``; a drift adds ``drift · t`` to the forces and
``drift`` to the loading slope.

Every step is vectorised over samples except the hysteresis pass, a loop
over the turning points of ``g`` (far fewer than the samples); 10⁶ samples
take 0.12–0.16 s of CPU on the shared two-core machine at load 6, simulated
or real (``python -m janssen.inference.validation.bench_events``, which also
times the whole ``janssen events`` command).
"""

import math
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pandas as pd

from ..models.constants import PAPER, Constants
from ..models.trace import TRUE_EVENT_COLUMNS
from .despike import hampel
from .errors import InputError
from .loading import Dataset, loading_start_columns
from .output import atomic_file
from .reading import KINDS, LOADING_START_COLUMNS, read_table

__all__ = ["EventsResult", "find_events", "summary_table", "write_events", "EVENT_COLUMNS",
           "MIN_SAMPLES", "reduce_trace", "trace_dataset"]

#: Columns of :attr:`EventsResult.events`: the cycle's number (its slip's, counted from
#: the first slip of the record: consecutive cycles have consecutive numbers, and a
#: cycle lost at a sampling gap leaves a gap), the simulator's true-event columns
#: (:data:`janssen.models.trace.TRUE_EVENT_COLUMNS`) and the ends of each cycle's
#: fitted loading line.
EVENT_COLUMNS = ["cycle", *TRUE_EVENT_COLUMNS, "force_start_fit_N", "force_max_fit_N"]
#: Fewest usable samples for a record to be analysed.
MIN_SAMPLES = 10
#: MAD → standard deviation for Gaussian data.
MAD_TO_SD = 1.4826
#: Largest relative departure of the median loading slope from ``kV`` in
#: clean stick-slip (a sticking slider loads the spring at exactly ``kV``).
STIFFNESS_TOLERANCE = 0.15


class EventsResult(NamedTuple):
    """The reduction of one force record at one velocity.

    Attributes
    ----------
    events : DataFrame
        One row per complete stick-slip cycle, columns :data:`EVENT_COLUMNS`:
        slip onset ``t_slip_s`` [s]; ``force_max_N`` just before and
        ``force_min_N`` just after the slip [N]; ``force_start_N``, the force
        the cycle's loading started from (the previous slip's ``F_min``), so
        that ``force_max_N ≈ force_start_N + kV t_stick_s`` is eq. (2)–(3);
        ``t_stick_s`` [s]; ``loading_slope_N_s`` [N/s]; ``amplitude_N =
        force_max_N − force_min_N`` [N]; ``force_start_fit_N`` and
        ``force_max_fit_N``, the least-squares loading line half a sampling
        interval before the cycle's first sample and after its last: the
        extremes of noisy samples are biased (by about one noise sd, outwards,
        and by up to kV·dt for the unseen moment of the slip), the line's ends
        are not, so fits use these. Empty for a steady record.
    regime : str
        ``"stick-slip"`` (at least one slip found) or ``"steady"``.
    summary : dict
        Per-velocity summary, JSON-ready (NaN where undefined): ``velocity_um_s``,
        ``regime``, ``n_samples``, ``n_slips`` (all slips found), ``n_events``
        (rows of ``events``), ``n_dropped`` (cycles lost because a slip fell in
        a sampling gap), mean and sd of ``force_max_N``, ``force_min_N``,
        ``amplitude_N`` and ``t_stick_s`` (keys ``force_max_mean_N``,
        ``force_max_sd_N``, ...), ``loading_slope_median_N_s``,
        ``load_rate_N_s`` (``kV``), ``stiffness_eff_N_m`` (median loading slope / V) and
        ``stiffness_probe_N_m`` (the k used), ``noise_sd_N``, ``n_spikes``
        (raw samples replaced by the Hampel filter), ``slip_duration_median_s``
        (onset to end), ``clean_stick_slip`` (True, False, or None when no
        velocity was given: then ``load_rate_N_s`` and ``stiffness_eff_N_m``
        are NaN) with a one-line ``verdict``, and for a
        steady record ``steady_force_N``, ``steady_force_sd_N`` (the sd of the
        samples, not of the mean) and ``steady_start_s`` (end of the excluded
        start-up).
    """

    events: pd.DataFrame
    regime: str
    summary: dict

    @property
    def n_events(self) -> int:
        """Number of complete cycles."""
        return len(self.events)


def find_events(time_s, force_N, *, velocity_um_s=None, constants: Constants = PAPER,
                n_sigma=8.0, gap_factor=2.5, min_drop_N=0.0, edge_samples=3,
                level_samples=7, despike_samples=3, spike_sigma=5.0,
                ring_fraction=0.25) -> EventsResult:
    """Find the slips of a force record and reduce it to stick-slip events.

    The method and the reasons for each constant are in the module docstring.

    Parameters
    ----------
    time_s, force_N : array_like
        Sample times [s] (strictly increasing where finite; irregular
        sampling and gaps allowed) and forces [N]; non-finite rows are
        missing samples.
    velocity_um_s : float, optional
        Driving velocity ``V`` [µm/s]; needed only for the effective stiffness
        and the verdict.
    constants : Constants
        Supplies the spring (probe) stiffness ``k`` [N/m] the effective one is
        compared with.
    n_sigma : float
        A slip is a fall of the despiked force by more than ``n_sigma · σ_d``.
    gap_factor : float
        A time step longer than ``gap_factor`` median steps is a sampling gap.
    min_drop_N : float
        Absolute floor on the fall of a slip [N], for records whose noise is
        not white.
    edge_samples : int
        ``F_max``/``F_min`` are the extremes of ``edge_samples + 1`` samples
        at the onset/end of the slip.
    level_samples : int
        Samples in the medians that confirm that a fall persists; a final fall
        counts as a slip only if its minimum is at least this many samples
        before the end of the record.
    despike_samples : int
        Longest spike [samples]; the running median spans ``2 ·
        despike_samples + 1`` samples.
    spike_sigma : float
        A raw sample further than ``spike_sigma · σ_d`` (plus the median's lag
        on a ramp) from the running median is a spike.
    ring_fraction : float
        After a fall ``D``, a rise smaller than ``ring_fraction · D`` is
        ringing of that slip, not a reload.

    Returns
    -------
    EventsResult

    Raises
    ------
    ValueError
        If the finite times are not strictly increasing or fewer than
        :data:`MIN_SAMPLES` samples are usable.
    """
    t, f = _usable(time_s, force_N)
    dt = np.diff(t)
    dt_med = float(np.median(dt))
    step = np.diff(f)
    median_step = float(np.median(step))
    deviation = np.abs(step - median_step)
    sigma_d = MAD_TO_SD * float(np.median(deviation))
    # Guards where the MAD is 0: a quantised record (most steps equal; its
    # resolution is the smallest non-zero deviation) or a noise-free one (a
    # few ulps of the force scale). They set the thresholds, not noise_sd_N.
    resolution = float(np.min(deviation[deviation > 0], initial=np.inf))
    tiny = 64 * np.finfo(float).eps * float(np.max(np.abs(f)))
    scale = max(sigma_d, resolution if math.isfinite(resolution) else 0.0, tiny)
    despiked, clean = hampel(f, despike_samples,
                               spike_sigma * scale + despike_samples * abs(median_step))
    drop = max(n_sigma * scale, min_drop_N)
    slips = _find_slips(despiked, drop, ring_fraction, 2.0 * scale, level_samples)
    slips = _slip_edges(t, despiked, clean, dt > gap_factor * dt_med, slips, edge_samples,
                        level_samples)
    base = {"velocity_um_s": None if velocity_um_s is None else float(velocity_um_s),
            "n_samples": int(t.size),
            "n_slips": int(slips["peak"].size),
            "n_spikes": int(np.count_nonzero(clean != f)),
            "noise_sd_N": sigma_d / math.sqrt(2.0)}
    if slips["peak"].size == 0:
        return _steady_result(t, f, base, n_sigma, constants)
    events = _cycles(t, clean, **slips)
    summary = _summarise(events, base, constants)
    summary.update(_verdict(summary, t[slips["end"]] - t[slips["onset"]]))
    return EventsResult(events, "stick-slip", summary)


def _usable(time_s, force_N):
    """Finite rows as float arrays; checks the order and the count."""
    t = np.asarray(time_s, dtype=float).ravel()
    f = np.asarray(force_N, dtype=float).ravel()
    if t.shape != f.shape:
        raise ValueError(f"find_events: time ({t.size}) and force ({f.size}) differ in length")
    keep = np.isfinite(t) & np.isfinite(f)
    t, f = t[keep], f[keep]
    if t.size < MIN_SAMPLES:
        raise ValueError(f"find_events: no usable data ({t.size} finite samples, "
                         f"need at least {MIN_SAMPLES})")
    if np.any(np.diff(t) <= 0):
        raise ValueError("find_events: time_s must be strictly increasing")
    return t, f


def _windows(index, lo, hi, n):
    """Index windows ``index + lo .. index + hi`` (inclusive) clipped to ``[0, n)``."""
    return np.clip(index[:, None] + np.arange(lo, hi + 1)[None, :], 0, n - 1)


def _turning_points(g):
    """Indices of the local extremes of ``g`` (a plateau counts once, at its
    first sample), with the first and last samples."""
    step = np.diff(g)
    moving = np.flatnonzero(step)
    if moving.size == 0:
        return np.array([0, g.size - 1])
    sign = np.sign(step[moving])
    turn = moving[np.flatnonzero(sign[1:] != sign[:-1])] + 1
    return np.concatenate([[0], turn, [g.size - 1]])


def _find_slips(g, drop, ring_fraction, near, level):
    """Peaks and troughs of the slips of the despiked force ``g``.

    A hysteresis pass over the turning points (module docstring, step 4):
    returns ``{"peak", "trough"}``, index arrays, one entry per slip.
    """
    index = _turning_points(g)
    values = g[index].tolist()
    peaks, troughs = [], []
    rising, best, at = True, values[0], 0
    top = best
    for j in range(1, len(values)):
        x = values[j]
        if rising:
            if x > best:
                best, at = x, j
            elif best - x > drop:
                peaks.append(at)
                rising, top, best, at = False, best, x, j
        else:
            if x < best:
                best, at = x, j
            elif x - best > drop and x - best > ring_fraction * (top - best):
                troughs.append(at)
                rising, best, at = True, x, j
    # A final fall is a slip only if the level after it was seen for a while.
    if not rising:
        if g.size - 1 - index[at] >= level:
            troughs.append(at)
        else:
            peaks.pop()
    peak = index[np.asarray(peaks, dtype=int)]
    trough = index[np.asarray(troughs, dtype=int)]
    return {"peak": peak, "trough": trough, "near": near, "drop": drop}


def _slip_edges(t, g, clean, gap, slips, edge, level):
    """Onset, end, ``F_max``/``F_min`` samples and gap flag of each slip.

    ``onset``: the last sample within ``near`` of the peak before the fall;
    ``end``: the first within ``near`` of the trough after it (both on the
    despiked force); ``peak``/``low``: the samples of ``F_max`` and ``F_min``;
    ``observed``: no sampling gap between onset and end. A fall whose
    ``level`` samples before the onset and after the end (medians) differ by
    less than the slip threshold is dropped: the remnant of a cluster of
    spikes that beat the running median.
    """
    peak, trough, near = slips["peak"], slips["trough"], slips["near"]
    n = clean.size
    onset, end = _onsets_and_ends(g, peak, trough, near)
    before = np.median(g[_windows(onset, -(level - 1), 0, n)], axis=1)
    after = np.median(g[_windows(end, 0, level - 1, n)], axis=1)
    persists = before - after > slips["drop"]
    onset, end = onset[persists], end[persists]
    rows = np.arange(onset.size)
    window = _windows(onset, -edge, 0, n)
    high = window[rows, np.argmax(clean[window], axis=1)]
    window = _windows(end, 0, edge, n)
    low = window[rows, np.argmin(clean[window], axis=1)]
    gaps = np.concatenate([[0], np.cumsum(gap)])   # gaps among the first i steps
    observed = gaps[end] - gaps[onset] == 0
    return {"onset": onset, "end": end, "peak": high, "low": low, "observed": observed}


def _onsets_and_ends(g, peak, trough, near):
    """Onset and end of each fall ``peak[i] .. trough[i]`` of ``g`` (:func:`_slip_edges`).

    All falls at once (a real record of 10⁶ samples has thousands): the samples
    of the falls, which are disjoint and ordered, are one index array, and the
    last (first) qualifying sample of each fall is a
    :func:`numpy.maximum.reduceat` (``minimum``) over it. The peak always
    qualifies as an onset and the trough as an end.
    """
    if peak.size == 0:
        return peak.copy(), peak.copy()
    length = trough - peak + 1
    first = np.concatenate([[0], np.cumsum(length)[:-1]])     # each fall's offset in index
    owner = np.repeat(np.arange(peak.size), length)
    index = np.arange(int(length.sum())) - first[owner] + peak[owner]
    value = g[index]
    onset = np.maximum.reduceat(np.where(value >= g[peak][owner] - near, index, -1), first)
    ended = (index >= onset[owner]) & (value <= g[trough][owner] + near)
    end = np.minimum.reduceat(np.where(ended, index, g.size), first)
    return onset, end


def _cycles(t, f, *, onset, end, peak, low, observed):
    """Event table of the complete cycles between consecutive slips.

    Cycle ``k`` runs from the end of slip ``k − 1`` to the onset of slip ``k``.
    """
    k = np.arange(1, peak.size)
    start, stop = end[k - 1], onset[k]
    # The loading line is fitted from the F_min sample after slip k − 1 to the F_max
    # sample before slip k, not over the whole stick: the onset and end lie up to
    # 2·scale down the fall (module docstring, step 5), and scale depends on the
    # sampling rate, so samples of the fall in the fit made the slope the rate's
    first, last = low[k - 1], peak[k]
    ok = observed[k] & observed[k - 1] & (stop > start) & (last > first)
    k, start, stop, first, last = k[ok], start[ok], stop[ok], first[ok], last[ok]
    slope, intercept = _loading_lines(t, f, first, last)
    # The slip began somewhere between the last loading sample and the next one
    # (and the loading restarted between the first sample after the drop and the
    # one before it): evaluate the line half an interval out, which removes the
    # bias of about kV·dt/2 that the sample itself carries.
    t_begin = 0.5 * (t[start - 1] + t[start]) - t[first]
    t_slip = 0.5 * (t[stop] + t[np.minimum(stop + 1, t.size - 1)]) - t[first]
    return pd.DataFrame({
        "cycle": k, "t_slip_s": t[stop], "force_max_N": f[peak[k]], "force_min_N": f[low[k]],
        "force_start_N": f[low[k - 1]], "t_stick_s": t[stop] - t[start],
        "loading_slope_N_s": slope, "amplitude_N": f[peak[k]] - f[low[k]],
        "force_start_fit_N": intercept + slope * t_begin,
        "force_max_fit_N": intercept + slope * t_slip}, columns=EVENT_COLUMNS)


def _loading_lines(t, f, start, stop):
    """Least-squares line of ``f`` against ``t − t[start]`` on each ``[start, stop]``
    segment: ``(slope, intercept)``.

    The segments are disjoint and ordered, so the sums of the normal equations
    are :func:`numpy.add.reduceat` over the samples, all segments in one pass.
    Time is taken from each segment's start to keep the sums well conditioned.
    """
    m = start.size
    if m == 0:
        return np.empty(0), np.empty(0)
    owner = np.zeros(f.size, dtype=np.int64)
    owner[start] = 1
    owner = np.maximum(np.cumsum(owner) - 1, 0)   # latest segment start at or before i
    tau = t - t[start][owner]
    bounds = np.column_stack([start, stop + 1]).ravel()

    def sums(values):  # padded so that stop + 1 = n is a valid index
        return np.add.reduceat(np.append(values, 0.0), bounds)[::2]

    s1 = (stop - start + 1).astype(float)
    st, sy, stt, sty = sums(tau), sums(f), sums(tau * tau), sums(tau * f)
    with np.errstate(invalid="ignore", divide="ignore"):
        slope = (s1 * sty - st * sy) / (s1 * stt - st * st)
    return slope, (sy - slope * st) / s1


def _steady_result(t, f, base, n_sigma, constants):
    """Steady sliding: mean and sd of the force after the start-up transient.

    The transient is the initial stretch below the record's median by more
    than ``max(4 × robust spread, n_sigma × noise sd)``; it is excluded.
    """
    level = float(np.median(f))
    spread = MAD_TO_SD * float(np.median(np.abs(f - level)))
    reached = np.flatnonzero(f >= level - max(4 * spread, n_sigma * base["noise_sd_N"]))
    steady = f[reached[0]:]
    summary = _summarise(pd.DataFrame(columns=EVENT_COLUMNS, dtype=float), base, constants)
    summary.update(regime="steady", steady_force_N=float(np.mean(steady)),
                   steady_force_sd_N=float(np.std(steady, ddof=1)) if steady.size > 1 else math.nan,
                   steady_start_s=float(t[reached[0]]), slip_duration_median_s=math.nan,
                   clean_stick_slip=False, verdict="steady sliding: no slip in the record")
    return EventsResult(pd.DataFrame(columns=EVENT_COLUMNS, dtype=float), "steady", summary)


def _verdict(summary, slip_s):
    """Is this clean stick-slip at ``kV``? (module docstring, step 7)."""
    k_eff, k = summary["stiffness_eff_N_m"], summary["stiffness_probe_N_m"]
    extra = {"slip_duration_median_s": float(np.median(slip_s))}
    if summary["n_events"] == 0:
        return {**extra, "clean_stick_slip": False,
                "verdict": "no complete stick-slip cycle in the record"}
    if not math.isfinite(k_eff):
        return {**extra, "clean_stick_slip": None,
                "verdict": "loading slope not compared with kV (no velocity given)"}
    ratio = k_eff / k
    if abs(ratio - 1) > STIFFNESS_TOLERANCE:
        return {**extra, "clean_stick_slip": False,
                "verdict": f"not clean stick-slip at kV: the force rises between slips at "
                           f"{ratio:.2f} kV (effective stiffness {k_eff:.4g} N/m against "
                           f"k = {k:g} N/m; tolerance {100 * STIFFNESS_TOLERANCE:g} %), so the "
                           f"slider moves between slips or k is wrong"}
    return {**extra, "clean_stick_slip": True,
            "verdict": f"clean stick-slip: loading at {ratio:.3f} kV"}


def _summarise(events, base, constants):
    """The per-velocity summary dict of an event table."""
    def stat(column, fn):
        values = events[column].to_numpy(dtype=float)
        if fn == "sd":
            return float(np.std(values, ddof=1)) if values.size > 1 else math.nan
        return float(np.mean(values)) if values.size else math.nan

    v = base["velocity_um_s"]
    slope = float(np.nanmedian(events["loading_slope_N_s"])) if len(events) else math.nan
    stiffness = slope / (v * 1e-6) if v else math.nan
    load_rate = constants.stiffness_N_m * v * 1e-6 if v else math.nan
    summary = {"velocity_um_s": v, "regime": "stick-slip", **base,
               "n_events": len(events), "n_dropped": max(base["n_slips"] - 1 - len(events), 0)}
    for column in ("force_max_N", "force_min_N", "amplitude_N", "t_stick_s"):
        name, unit = column.rsplit("_", 1)
        summary[f"{name}_mean_{unit}"] = stat(column, "mean")
        summary[f"{name}_sd_{unit}"] = stat(column, "sd")
    summary.update(loading_slope_median_N_s=slope, load_rate_N_s=load_rate,
                   stiffness_eff_N_m=stiffness,
                   stiffness_probe_N_m=constants.stiffness_N_m,
                   steady_force_N=math.nan, steady_force_sd_N=math.nan, steady_start_s=math.nan)
    return summary


def summary_table(results) -> pd.DataFrame:
    """One row per record (velocity) of :attr:`EventsResult.summary`, sorted by V.

    This is the hand-over to the stickslip scene (mean and sd of ``F_max``,
    mean ``F_min``, number of events and mean stick time at each velocity)
    and, for steady records, to the column scene (the steady force).
    """
    table = pd.DataFrame([r.summary for r in results])
    return table.sort_values("velocity_um_s", kind="stable").reset_index(drop=True)


# ---------------------------------------------------------------- command line

REQUIRED = KINDS["trace"].required[0]
#: Why a fit refuses a record without a velocity, and what to do.
NO_VELOCITY_FIT = ("fitting a record needs its drive velocity: --set velocity_um_s=V, or a "
                   "velocity_um_s column (janssen events finds the slips without it, and "
                   "takes --velocity-um-s)")
#: What a record without a velocity lacks in ``janssen events``, and what gives it.
NO_VELOCITY_NOTE = ("no drive velocity: the loading rate kV, the effective stiffness and the "
                    "verdict against kV are not available; give --velocity-um-s V (or a "
                    "velocity_um_s column)")
OPTIONAL = KINDS["trace"].optional  # displacement_um is read and not used


def _read_trace(path):
    """Read a trace CSV with the shared reader (:func:`.reading.read_table`).

    The rules are those of every file (:mod:`.reading`): BOM, CRLF, comment
    lines, ``;`` with decimal commas, unknown columns ignored. Empty or NaN
    times and forces are missing samples, kept as NaN here and dropped by
    :func:`_check_trace`. Returns the :class:`~.reading.Table`.
    """
    return read_table(path, kind="trace")


def _check_trace(table, velocity_option, *, need_velocity=True):
    """Rules of a record beyond its cells; returns the usable rows and V [µm/s].

    V is the file's ``velocity_um_s`` or ``velocity_option``; without either it is
    None when ``need_velocity`` is false (``janssen events`` finds the slips
    without it), else an error.
    """
    frame, path, rows = table.frame, table.path, table.rows
    usable = np.isfinite(frame["time_s"].to_numpy()) & np.isfinite(frame["force_N"].to_numpy())
    if usable.sum() < MIN_SAMPLES:
        raise InputError(f"no usable data ({int(usable.sum())} rows with a finite time_s and "
                         f"force_N, need at least {MIN_SAMPLES})", file=path)
    force = frame["force_N"].to_numpy()[usable]
    if np.quantile(force, 0.75) < 0:
        # A probe that reads the push as negative: the detector looks for the
        # spring force falling at a slip, which in this record is a rise. Refused
        # rather than negated, so that the sign convention stays the user's call.
        raise InputError(f"force_N is negative on three quarters of the samples (median "
                         f"{np.median(force):.4g} N): the spring force must be positive, "
                         "rising while stuck and falling at a slip; negate the column",
                         file=path, column="force_N")
    velocity = velocity_option
    if "velocity_um_s" in frame:
        v = frame["velocity_um_s"].to_numpy()
        given = np.flatnonzero(np.isfinite(v))
        if given.size:
            differs = np.flatnonzero(np.abs(v[given] - v[given[0]]) > 1e-9 * abs(v[given[0]]))
            if differs.size:
                i = int(given[differs[0]])
                raise InputError("velocity_um_s must be constant in a trace (one record, one V)",
                                 file=path, row=int(rows[i]), column="velocity_um_s")
            column_v = float(v[given[0]])
            if velocity is not None and not math.isclose(velocity, column_v, rel_tol=1e-9):
                raise InputError(f"the velocity given ({velocity:g} um/s, --velocity-um-s or "
                                 f"--set velocity_um_s) contradicts the file's velocity_um_s "
                                 f"{column_v:g}", file=path, column="velocity_um_s")
            velocity = column_v
    if velocity is None:
        if not need_velocity:
            return frame[usable].reset_index(drop=True), None
        raise InputError(f"no velocity: {NO_VELOCITY_FIT}", file=path, column="velocity_um_s")
    if not (math.isfinite(velocity) and velocity > 0):
        raise InputError(f"velocity must be positive (got {velocity:g} um/s)", file=path,
                         column="velocity_um_s")
    return frame[usable].reset_index(drop=True), velocity


def _output_table(result, usable, velocity):
    """EVENTS.csv: the events with their velocity (and height, RH at the slip);
    for a steady record one row of the column scene (force_N, force_sd_N).
    Without a velocity (``velocity`` None) there is no velocity_um_s column."""
    if result.regime == "steady":
        s = result.summary
        table = pd.DataFrame({"velocity_um_s": [velocity], "force_N": [s["steady_force_N"]],
                              "force_sd_N": [s["steady_force_sd_N"]]})
        if velocity is None:
            table = table.drop(columns="velocity_um_s")
        extra = {name: [float(usable[name].median())] for name in ("height_mm", "rh_pct")
                 if name in usable and usable[name].notna().any()}
        return table.assign(**extra)
    table = result.events.copy()
    if velocity is not None:
        table.insert(0, "velocity_um_s", velocity)
    time = usable["time_s"].to_numpy()
    at = np.clip(np.searchsorted(time, table["t_slip_s"].to_numpy()), 0, len(time) - 1)
    for name in ("height_mm", "rh_pct"):
        if name in usable and usable[name].notna().any():
            table[name] = usable[name].ffill().bfill().to_numpy()[at]
    return table


def _csv_text(table) -> str:
    """EVENTS.csv's text: what ``table.to_csv(index=False, float_format="%.10g")``
    writes (NaN as an empty cell), formatted a row at a time, which is ~10×
    faster than pandas' writer on a record's few thousand events (0.1 s of a
    10⁶-sample ``janssen events``)."""
    values = table.to_numpy(dtype=float)
    row_format = ",".join(["%.10g"] * values.shape[1])
    if np.isnan(values).any():
        lines = (",".join("" if math.isnan(v) else "%.10g" % v for v in row) for row in values)
    else:
        lines = (row_format % tuple(row) for row in values.tolist())
    return "\n".join([",".join(table.columns), *lines, ""])


def _human(result, path, output, n_rows):
    """A few lines a person reads first."""
    s = result.summary
    v = s["velocity_um_s"]
    at_v = f"at V = {v:g} um/s" if v is not None else "(no velocity given)"
    note = [f"  note             {NO_VELOCITY_NOTE}"] if v is None else []
    if result.regime == "steady":
        return "\n".join([
            f"{path}: steady sliding {at_v} (no slip in {s['n_samples']} samples)",
            f"  mean force       {s['steady_force_N']:.4f} ± {s['steady_force_sd_N']:.4f} N (sd)",
            f"  noise            {1e3 * s['noise_sd_N']:.2f} mN (robust, from first differences)",
            *note,
            f"wrote {output} (1 row: force_N, force_sd_N for the column scene)"])
    lines = [f"{path}: stick-slip {at_v}, {s['n_slips']} slips, "
             f"{s['n_events']} complete cycles ({s['n_dropped']} dropped at sampling gaps)",
             f"  verdict          {s['verdict']}"]
    if s["n_events"]:
        lines += [
            f"  slip amplitude   {s['amplitude_mean_N']:.4f} ± {_sd(s['amplitude_sd_N'])} N",
            f"  F_max / F_min    {s['force_max_mean_N']:.4f} ± {_sd(s['force_max_sd_N'])} N / "
            f"{s['force_min_mean_N']:.4f} ± {_sd(s['force_min_sd_N'])} N",
            f"  stick time       {s['t_stick_mean_s']:.4g} ± {_sd(s['t_stick_sd_s'], '.3g')} s",
            _slope_line(s),
            f"  slip duration    {1e3 * s['slip_duration_median_s']:.3g} ms (median); "
            f"{s['n_spikes']} spike samples replaced"]
    lines += [f"  noise            {1e3 * s['noise_sd_N']:.2f} mN (robust, from first differences)",
              *note, f"wrote {output} ({n_rows} rows)"]
    return "\n".join(lines)


def _slope_line(s):
    """The loading slope against kV, or n/a for what needs the velocity."""
    slope = f"  loading slope    {s['loading_slope_median_N_s']:.4e} N/s (median)"
    if not math.isfinite(s["stiffness_eff_N_m"]):
        return f"{slope}; kV and the effective stiffness: n/a (no velocity)"
    k_rel = 100 * (s["stiffness_eff_N_m"] / s["stiffness_probe_N_m"] - 1)
    return (f"{slope}, kV = {s['load_rate_N_s']:.4e} N/s -> effective stiffness "
            f"{s['stiffness_eff_N_m']:.5g} N/m (probe k = {s['stiffness_probe_N_m']:g} N/m, "
            f"{k_rel:+.2f} %)")


def _sd(value, fmt=".4f"):
    return "n/a" if not math.isfinite(value) else format(value, fmt)


def _jsonable(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, np.generic):
        return _jsonable(value.item())
    return value


def reduce_trace(path, *, velocity_um_s=None, constants: Constants = PAPER, table=None,
                 need_velocity=True):
    """Read a force record and reduce it: ``(EventsResult, usable samples, V)``.

    ``table``: the record already read by :func:`_read_trace` (not read again).
    ``need_velocity``: a record without a velocity (no ``velocity_um_s`` column,
    no ``velocity_um_s`` argument) is an error (a fit needs V); if false, its
    slips are found and V is None (what needs V is NaN in the summary).
    """
    usable, velocity = _check_trace(table or _read_trace(path), velocity_um_s,
                                    need_velocity=need_velocity)
    result = find_events(usable["time_s"], usable["force_N"], velocity_um_s=velocity,
                         constants=constants)
    return result, usable, velocity


def trace_dataset(path, *, velocity_um_s=None, constants: Constants = PAPER, table=None):
    """A force record as a dataset the scenes can fit (DESIGN.md §3, trace).

    A stick-slip record becomes a ``stickslip`` dataset with one row per
    complete cycle: ``force_min_N`` is the force that cycle's loading started
    from (the previous slip's F_min, so ``F_max = F_min + kV t_stick`` is
    eqs. (2)–(3)) and ``force_max_N`` the force at its slip, both read off
    the cycle's fitted loading line (unbiased by the noise); the
    event-to-event spread thus enters the likelihood through the rows
    themselves. A steady record becomes a ``column`` dataset of one row, its
    mean force with ``force_sd_N`` the sd of the samples (the fluctuation, a
    conservative uncertainty for the mean). Without a height column the
    paper's H = 77 mm is used.
    """
    # local: the scene module and the model builders it imports cost ~70 ms that
    # `janssen events` (this module's other user) never needs
    from janssen.models.scene_stickslip import DEFAULT_HEIGHT_M

    table = table or _read_trace(path)
    read = {"ignored": table.ignored, "notes": table.notes}
    in_file = tuple(table.frame.columns)
    result, usable, velocity = reduce_trace(path, velocity_um_s=velocity_um_s,
                                            constants=constants, table=table)
    table = _output_table(result, usable, velocity)
    if "height_mm" not in table:
        table["height_mm"] = DEFAULT_HEIGHT_M * 1e3
    if result.regime == "steady":
        frame = table[["height_mm", "velocity_um_s", "force_N", "force_sd_N"]
                      + [c for c in ("rh_pct",) if c in table]].assign(direction=1.0)
        kind = "column"
    else:
        if result.n_events == 0:
            raise InputError("stick-slip record with no complete cycle to fit", file=path)
        # the start and slip of each cycle's loading as an events table's are read
        # (loading.loading_start_columns): the fitted line's ends
        cycles = loading_start_columns(table[["force_min_N", "force_max_N",
                                              *LOADING_START_COLUMNS]], path=path)
        frame = pd.DataFrame({"velocity_um_s": table["velocity_um_s"],
                              "cycle": table["cycle"],
                              "force_min_N": cycles["force_min_N"],
                              "force_max_N": cycles["force_max_N"],
                              "height_mm": table["height_mm"],
                              "regime": "stick-slip",
                              **({"rh_pct": table["rh_pct"]} if "rh_pct" in table else {})})
        kind = "stickslip"
    frame = frame.reset_index(drop=True)
    # "given": the dataset's columns that the record supplies (the reduction
    # makes force_min_N, force_max_N or the steady force from the samples; the
    # height is the default unless the record has one, the direction always), so
    # that the report's assumptions name what was assumed and nothing else
    defaulted = {"direction"} | ({"height_mm"} - set(in_file))
    given = tuple(c for c in frame.columns if c not in defaulted)
    if result.regime != "steady":   # the cycles' columns the loading was read from
        given += tuple(c for c in LOADING_START_COLUMNS if c in table)
    return Dataset(path=Path(path), scene=kind, kind=kind, frame=frame,
                   rows=np.arange(2, len(frame) + 2), given=given, **read)


def write_events(trace, output, *, velocity_um_s=None, stiffness_N_m=None):
    """Reduce a record and write EVENTS.csv whole (``janssen events``).

    Parameters
    ----------
    trace, output : str or Path
        The record (CSV) and the events file to write (atomically: the
        previous file or none on an error).
    velocity_um_s : float, optional
        Drive velocity [µm/s] when the record has no ``velocity_um_s`` column.
    stiffness_N_m : float, optional
        Spring stiffness k [N/m] (default: the paper's probe).

    Returns
    -------
    (EventsResult, dict, str)
        The result, its JSON payload and the lines a person reads.
    """
    if Path(output).is_dir():
        raise InputError("output is a folder; give a file name such as EVENTS.csv",
                         file=output)
    constants = PAPER
    if stiffness_N_m is not None:
        if not (math.isfinite(stiffness_N_m) and stiffness_N_m > 0):
            raise InputError(f"--stiffness-N-m must be positive (got {stiffness_N_m:g})")
        constants = PAPER.with_values(stiffness_N_m=stiffness_N_m)
    result, usable, velocity = reduce_trace(trace, velocity_um_s=velocity_um_s,
                                            constants=constants, need_velocity=False)
    table = _output_table(result, usable, velocity)
    with atomic_file(output) as tmp:
        Path(tmp).write_text(_csv_text(table), encoding="utf-8")
    payload = {"file": str(trace), "output": str(output),
               **{k: _jsonable(v) for k, v in result.summary.items()},
               "constants": constants.as_dict(),
               "notes": [NO_VELOCITY_NOTE] if velocity is None else []}
    return result, payload, _human(result, trace, output, len(table))
