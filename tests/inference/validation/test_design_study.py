"""Predicted against realised information (slow, ~1 min): ``janssen design``'s EIG about a
slider's b matches, on average over 20 replicates from known truths, the entropy
reduction that refitting with the simulated measurement realises, and the recommended
candidate beats a random one in most replicates (:mod:`janssen.inference.validation.
design_study`; the table is printed, run with ``-s`` to see it)."""

import pytest
from janssen.inference.validation.design_study import design_study, format_design_study


@pytest.mark.slow
def test_predicted_information_is_realised_and_the_recommendation_wins():
    summary = design_study(replicates=20, seed=0)
    print(format_design_study(summary))
    for role in ("recommended", "random"):
        s = summary[role]
        assert abs(s["difference_mean"]) <= 2.0 * s["difference_se"] + 0.02, \
            f"{role}: realised − predicted {s['difference_mean']:+.3f} ± " \
            f"{s['difference_se']:.3f} nats (predicted {s['predicted_mean']:.3f})"
    assert summary["wins"] >= 0.7, f"recommended beat random in {summary['wins']:.0%} only"
