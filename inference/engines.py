"""Inference engines: each returns an ``xarray.DataTree`` with the same groups.

Every engine gives ``posterior`` (chain, draw), and the fitting layer adds
``log_likelihood``, ``posterior_predictive`` and ``observed_data`` the same
way for all, so that summaries, figures and comparisons do not care which
engine ran (DESIGN.md §5).
"""

import logging
import os
import time
import warnings

__all__ = ["run_engine", "ENGINES", "EngineUnavailable"]

ENGINES = ("nuts", "nutpie", "laplace", "advi", "grid")


class EngineUnavailable(Exception):
    """The engine needs an optional package that is not installed."""


def quiet_pymc():
    """Silence PyMC's progress logging and known-harmless compile warnings."""
    logging.getLogger("pymc").setLevel(logging.ERROR)
    logging.getLogger("pytensor").setLevel(logging.ERROR)
    # The stick-time Op has a NumPy perform; Numba runs it in object mode, as intended.
    warnings.filterwarnings("ignore", message="Numba will use object mode")
    warnings.filterwarnings("ignore", message=".*We recommend running at least 4 chains")


def run_engine(model, *, engine="nuts", draws=1000, tune=None, chains=2, seed=0,
               initvals=None):
    """Sample the posterior of ``model`` with ``engine``.

    Parameters
    ----------
    model : pymc.Model
    engine : str
        One of :data:`ENGINES`.
    draws, tune, chains : int
        Budget; ``tune`` defaults to ``draws``.
    seed : int
        Seed of every random number used, for reproducible output.
    initvals : list of dict, optional
        Starting point of each chain ``{variable: value}`` (constrained
        space); given, PyMC's own jitter is switched off.

    Returns
    -------
    tree : xarray.DataTree
        With a ``posterior`` group (and ``sample_stats`` for MCMC).
    timing : dict
        ``{"sample_s": ...}``, seconds spent in the engine.
    """
    import pymc as pm

    quiet_pymc()
    tune = draws if tune is None else tune
    start = time.perf_counter()
    if engine == "nuts":
        tree = pm.sample(draws=draws, tune=tune, chains=chains,
                         cores=min(chains, os.cpu_count() or 1), random_seed=seed,
                         progressbar=False, compute_convergence_checks=False, model=model,
                         initvals=initvals, init="adapt_diag" if initvals else "auto")
    elif engine == "nutpie":
        try:
            import nutpie  # noqa: F401
        except ImportError:
            raise EngineUnavailable("engine nutpie needs the optional package nutpie "
                                    "(pip install 'janssen[nutpie]')") from None
        tree = pm.sample(draws=draws, tune=tune, chains=chains, random_seed=seed,
                         nuts_sampler="nutpie", progressbar=False, model=model,
                         initvals=initvals,
                         compute_convergence_checks=False)
    else:
        raise EngineUnavailable(f"engine {engine!r} is not available yet")
    return tree, {"sample_s": time.perf_counter() - start}
