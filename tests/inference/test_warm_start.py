"""A fit warm-started from an earlier one (``janssen.fit(..., warm_start=earlier)``,
inference/fitting.py, inference/engines.py ``check_warm_start``).

What is proved here, on the bundled default column file (2 chains × 1000 draws, the
default budget; about 10 s in all, most of it the first fit's compile):

- a warm refit of the same data samples the same posterior as a cold fit: every
  reported mean within 4 Monte Carlo errors of the cold fit's, R-hat < 1.01, no
  divergences; it is recorded (``timing["warm_started_from_fit"]``, in fit.json's
  ``timing`` too) and its chains start from the earlier step sizes and metrics;
- another file of the same design (the forces 3 % larger) takes the same warm start;
- a warm start is refused in one line (InputError) from a fit of another design
  (the stick-slip file's parameters), from a fit of another engine (laplace), and
  for a fit of another engine; the refusal comes before any sampling.
"""

import math

import janssen
import numpy as np
import pandas as pd
import pytest
from helpers.paths import REPO
from janssen.inference.engines import WARM_START_TUNE, adaptation_in_layout
from janssen.inference.errors import InputError
from janssen.inference.fitting import result_json

DATA = REPO / "data"
DEFAULT = DATA / "column_height_16um.csv"


@pytest.fixture(scope="module")
def cold():
    return janssen.fit(DEFAULT)


def assert_same_posterior(warm, cold, label):
    for name, c in cold.summary.items():
        w = warm.summary[name]
        mc_error = math.hypot(c["sd"] / math.sqrt(c["ess_bulk"]),
                              w["sd"] / math.sqrt(w["ess_bulk"]))
        gap = abs(w["mean"] - c["mean"]) / mc_error
        assert gap < 4, (f"{label}: {name} mean {w['mean']:.6g} against the cold fit's "
                         f"{c['mean']:.6g}: {gap:.1f} Monte Carlo errors apart")
    d = warm.diagnostics
    assert d["max_r_hat"] < 1.01, f"{label}: max R-hat {d['max_r_hat']:.4f}"
    assert d["divergences"] == 0, f"{label}: {d['divergences']} divergences"


def test_a_warm_refit_of_the_same_data_samples_the_same_posterior(cold):
    warm = janssen.fit(DEFAULT, warm_start=cold)
    assert_same_posterior(warm, cold, "warm refit")
    assert warm.timing["warm_started_from_fit"] and not cold.timing["warm_started_from_fit"]
    assert result_json(warm)["timing"]["warm_started_from_fit"] == 1
    assert warm.timing["tune"] == WARM_START_TUNE < cold.timing["tune"], warm.timing["tune"]
    # the metric is the earlier fit's, kept (the step size alone was tuned)
    for before, after in zip(cold.adaptation["chains"], warm.adaptation["chains"], strict=True):
        assert np.array_equal(before["inverse_mass"], after["inverse_mass"])
        assert before["step_size"] != after["step_size"]


def test_another_file_of_the_same_design_takes_the_warm_start(cold, tmp_path):
    frame = pd.read_csv(DEFAULT)
    frame["force_N"] *= 1.03
    other = tmp_path / "column_heavier.csv"
    frame.to_csv(other, index=False)
    warm = janssen.fit(other, warm_start=cold)
    assert warm.timing["warm_started_from_fit"]
    d = warm.diagnostics
    assert d["max_r_hat"] < 1.01 and d["divergences"] == 0, d
    # these data's own posterior, not the earlier one's: larger forces, larger K·µ
    assert warm.summary["p"]["mean"] > cold.summary["p"]["mean"] + 3 * cold.summary["p"]["sd"]


def test_a_warm_start_of_another_design_or_engine_is_refused_in_one_line(cold):
    laplace = janssen.fit(DEFAULT, engine="laplace", predictive=False)
    cases = [
        (dict(datasets=DATA / "stickslip.csv", warm_start=cold), "another design"),
        (dict(datasets=DEFAULT, warm_start=laplace), "not sampled by engine 'nuts'"),
        (dict(datasets=DEFAULT, engine="laplace", warm_start=cold), "takes no warm start"),
        (dict(datasets=DEFAULT, warm_start=cold.summary), "expected an earlier fit"),
    ]
    for kwargs, why in cases:
        with pytest.raises(InputError) as err:
            janssen.fit(**kwargs)
        message = str(err.value)
        assert why in message and "\n" not in message, message


def test_the_earlier_metric_follows_the_names_where_the_order_differs():
    """A fresh model and the frozen template of one design can order their value
    variables differently (the stick-slip file's do): the metric is permuted by name."""
    # earlier order: a (2,), b (); this model's: b, a; dense and diagonal metrics
    dense = np.array([[1.0, 0.1, 0.2], [0.1, 2.0, 0.3], [0.2, 0.3, 3.0]])
    adaptation = {"engine": "nuts", "layout": [("a", (2,)), ("b", ())],
                  "chains": [{"step_size": 0.5, "inverse_mass": dense},
                             {"step_size": 0.7, "inverse_mass": np.array([1.0, 2.0, 3.0])}]}
    got = adaptation_in_layout(adaptation, [("b", (), 1), ("a", (2,), 2)])
    # b's variance 3 first, then a's block; the covariances move with them
    want = np.array([[3.0, 0.2, 0.3], [0.2, 1.0, 0.1], [0.3, 0.1, 2.0]])
    assert np.array_equal(got[0]["inverse_mass"], want), got[0]["inverse_mass"]
    assert np.array_equal(got[1]["inverse_mass"], [3.0, 1.0, 2.0]), got[1]["inverse_mass"]
    assert [c["step_size"] for c in got] == [0.5, 0.7]
