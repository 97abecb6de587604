"""One SBC simulation's ranks and interval coverage (:mod:`.calibration`, :mod:`.pooled_sbc`)."""

import numpy as np

__all__ = ["COVERAGE_LEVELS", "rank_record"]

#: Central interval masses whose coverage is reported.
COVERAGE_LEVELS = (0.5, 0.94)


def rank_record(draws, truth, names, *, thin, rank_draws) -> dict:
    """``truth``, ``rank`` (0…L among every ``thin``-th of the first ``L·thin`` draws),
    ``in_50`` / ``in_94`` (truth inside the central interval of all draws), ``mean`` and
    ``sd`` per name of ``names``."""
    record = {"truth": {n: truth[n] for n in names},
              "rank": {n: int(np.sum(draws[n][::thin][:rank_draws] < truth[n])) for n in names}}
    for level in COVERAGE_LEVELS:
        q = [(1 - level) / 2, (1 + level) / 2]
        record[f"in_{round(100 * level)}"] = {
            n: bool(np.quantile(draws[n], q[0]) <= truth[n] <= np.quantile(draws[n], q[1]))
            for n in names}
    record["mean"] = {n: float(np.mean(draws[n])) for n in names}
    record["sd"] = {n: float(np.std(draws[n])) for n in names}
    return record
