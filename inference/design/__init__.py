"""``janssen design``: which measurement to make next, by expected information gain.

The fitted posterior of FILE... is the prior of the next experiment (DESIGN.md §7).
Each candidate of a menu (one row: a scene, its conditions, repeats) is simulated
from today's draws and scored by the expected reduction of the entropy of a
target's marginal (a parameter or product: ``beta_s``, ``b_slider``, ``kappa``,
``p``, ``K``, ...) or by the mutual information between the new data and which law
holds (``gap``: shared, K_moves, mu_differs), per lab hour.

Modules, in the order a run uses them:

============== ===============================================================
:mod:`.menu`   the menu CSV and the default menu
:mod:`.draws`  today's draws as blocks, completed from the priors
:mod:`.candidates` per-scene simulation of new rows and their likelihood, on
               the forward functions of :mod:`janssen.models`
:mod:`.estimators` nested Monte Carlo EIG, the Gaussian fallback, the gap's MI
:mod:`.cost`   lab hours of a candidate
:mod:`.run`    the run: fit, score, rank, recommend (a greedy batch)
:mod:`.report` text, JSON, design.csv and the figure
============== ===============================================================

The names below resolve lazily (PEP 562), so that reading a menu
(:mod:`.menu`, what ``janssen design`` checks before any fit) loads neither Numba's
stick-time solvers nor PyMC.
"""

__all__ = ["GAP_TARGET", "DesignResult", "design_from_blocks", "run_design"]


def __getattr__(name):
    if name in __all__:
        # local: .run imports the candidates' solvers (Numba), see the docstring above
        from . import run

        return getattr(run, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
