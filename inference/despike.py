"""Running median and Hampel filter of a force record, in NumPy alone.

:func:`janssen.inference.events.find_events` finds slips on the running
median of the force (blind to spikes of up to ``half_width`` samples, yet
keeping step edges where they are) and replaces by it the raw samples that
stray from it (a Hampel filter). ``scipy.ndimage.median_filter`` computes the
same values (``tests/inference/test_despike.py::test_equals_scipy_median_filter_bit_for_bit``
holds them equal), and in a fit process, where SciPy is loaded already, its
import costs ~0.1 s. But ``janssen events`` loads no SciPy otherwise: there
the import costs 1.2 s (measured after an events run), and ``janssen events
data/traces/trace_1um_s.csv`` took 2.2–3.6 s with ``median_filter`` against
1.2–2.9 s with this module (three interleaved rounds on the loaded two-core
machine, the same events table written), so the network stays.

The window of 7 (``half_width = 3``, the detector's default) is a selection
network: Devillard's 13 compare-exchange steps for the median of 7 ("Fast
median search: an ANSI C implementation", 1998, ``opt_med7``), each a
vectorised :func:`numpy.minimum` / :func:`numpy.maximum` of whole shifted
copies of the record, computing only the outputs a later step reads (20
of 26). A median is a selection, not arithmetic, so the values are exactly
those of ``median_filter(f, size=7, mode="nearest")``: every step returns
one of its inputs. Any other width takes :func:`numpy.partition` on a
strided window view (O(n·w), no copy of the windows). Measured on 10⁶
samples, one run on the loaded two-core machine: network 0.05 s, ndimage's
filter 0.10 s (after its 1.1 s import), ``np.partition`` 0.21 s,
``np.median`` 0.35 s (``python -m janssen.inference.validation.bench_events``
times the detector as a whole).
"""

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

__all__ = ["running_median", "hampel", "MEDIAN_OF_7"]

#: Devillard's ``opt_med7``: compare-exchange steps ``(i, j)`` (after a step,
#: ``x[i] <= x[j]``) that leave the median of ``x[0..6]`` in ``x[3]``.
MEDIAN_OF_7 = ((0, 5), (0, 3), (1, 6), (2, 4), (0, 1), (3, 5), (2, 6), (2, 3), (3, 6),
               (4, 5), (1, 4), (1, 3), (3, 4))


def _needed_outputs(steps, result):
    """For each step ``(i, j)``: whether its minimum and its maximum are read
    later (by a step or as the result), so that unread ones are not computed."""
    needed, plan = {result}, []
    for i, j in reversed(steps):
        low, high = i in needed, j in needed
        plan.append((i, j, low, high))
        if low or high:
            needed |= {i, j}
    return tuple(reversed(plan))


_MEDIAN_OF_7_PLAN = _needed_outputs(MEDIAN_OF_7, 3)


def running_median(f, half_width):
    """Median of ``f`` over windows of ``2 · half_width + 1`` samples centred on each.

    Parameters
    ----------
    f : numpy.ndarray
        1-D float array (finite values).
    half_width : int
        Samples on each side of the centre (≥ 0).

    Returns
    -------
    numpy.ndarray
        Same length as ``f``; near the ends the edge samples are repeated
        (``scipy.ndimage.median_filter``'s ``mode="nearest"``).
    """
    f = np.asarray(f, dtype=float)
    if half_width < 0:
        raise ValueError(f"running_median: half_width must be >= 0 (got {half_width})")
    if half_width == 0 or f.size == 0:
        return f.copy()
    padded = np.pad(f, half_width, mode="edge")
    width = 2 * half_width + 1
    if width == 7:
        x = [padded[k:k + f.size] for k in range(width)]   # views: no copy
        for i, j, low, high in _MEDIAN_OF_7_PLAN:
            if low and high:
                x[i], x[j] = np.minimum(x[i], x[j]), np.maximum(x[i], x[j])
            elif low:
                x[i] = np.minimum(x[i], x[j])
            elif high:
                x[j] = np.maximum(x[i], x[j])
        return np.array(x[3])   # a copy, in case no step wrote x[3] (never for 7)
    windows = sliding_window_view(padded, width)
    return np.partition(windows, half_width, axis=1)[:, half_width]


def hampel(f, half_width, threshold):
    """``(g, clean)``: the running median ``g`` of ``f`` (:func:`running_median`)
    and ``f`` with every sample further than ``threshold`` from ``g`` replaced
    by ``g`` (a Hampel filter: real samples are kept, spikes are not)."""
    g = running_median(f, half_width)
    return g, np.where(np.abs(f - g) > threshold, g, f)
