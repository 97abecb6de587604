"""The running median of inference/despike.py is the median, exactly, at every edge.

References independent of the code under test: ``sorted(window)[h]`` in a
Python loop over edge-padded windows, and ``scipy.ndimage.median_filter``
(the filter it replaces on the ``janssen events`` path). The selection
network is proved on all 2⁷ zero-one inputs (the 0-1 principle: a network of
compare-exchange steps that selects the median of every 0-1 input selects it
of every input). Runs in well under a second.
"""

import itertools

import numpy as np
import pytest
from janssen.inference.despike import MEDIAN_OF_7, hampel, running_median
from scipy.ndimage import median_filter


def _loop_median(f, h):
    """Median of each window of 2h + 1 edge-padded samples, by sorting in Python."""
    padded = [f[0]] * h + list(f) + [f[-1]] * h
    return np.array([sorted(padded[i:i + 2 * h + 1])[h] for i in range(len(f))])


def test_network_selects_the_median_of_every_zero_one_input():
    for bits in itertools.product((0.0, 1.0), repeat=7):
        x = list(bits)
        for i, j in MEDIAN_OF_7:
            x[i], x[j] = min(x[i], x[j]), max(x[i], x[j])
        assert x[3] == sorted(bits)[3], f"median of {bits}: network gives {x[3]}"


@pytest.mark.parametrize("h", [0, 1, 2, 3, 4, 7])
@pytest.mark.parametrize("n", [1, 2, 3, 6, 7, 8, 50])
def test_equals_the_sorted_window_at_the_edges(h, n):
    rng = np.random.default_rng(100 * h + n)
    for f in (rng.normal(size=n), rng.integers(0, 3, size=n).astype(float)):  # with ties
        got = running_median(f, h)
        assert got.shape == f.shape
        want = _loop_median(f, h)
        assert np.array_equal(got, want), f"h={h}, n={n}: {got} != {want}"


@pytest.mark.parametrize("h", [3, 5])
def test_equals_scipy_median_filter_bit_for_bit(h):
    rng = np.random.default_rng(h)
    f = np.cumsum(rng.normal(size=20_000)) + rng.standard_cauchy(20_000)   # drift and spikes
    want = median_filter(f, size=2 * h + 1, mode="nearest")
    got = running_median(f, h)
    assert np.array_equal(got, want), f"{np.count_nonzero(got != want)} samples differ"


def test_negative_half_width_refused():
    with pytest.raises(ValueError, match="half_width"):
        running_median(np.ones(5), -1)


def test_hampel_replaces_spikes_keeps_a_step():
    f = np.r_[np.zeros(20), np.ones(20)]
    f[5], f[30:32] = 10.0, -9.0   # a 1-sample and a 2-sample spike
    g, clean = hampel(f, 3, 0.5)
    want = np.r_[np.zeros(20), np.ones(20)]
    assert np.array_equal(clean, want), f"samples left: {np.flatnonzero(clean != want)}"
    assert np.array_equal(g, want), "the running median moved the step edge"
