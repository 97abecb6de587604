"""Our NUTS (inference/sampler.py) against PyMC's own NUTS and nutpie on the project's models.

The sampler's own tests check it on targets whose moments are known exactly;
these check it on a column model (data/column_height_16um.csv, the default
file) and a stick-slip model (data/slider_stickslip.csv: the slider's cycles,
the strength-scatter likelihood with its Jacobian), against ``pm.sample`` with
PyMC's sampler named explicitly (PyMC 6.5 switches ``pm.sample`` to nutpie
where it is installed). Each reference runs its own defaults (1000 tuning
steps, target acceptance 0.8, jittered start); ours the same tuning length and
target from its Laplace warm start, so that the efficiency compared is the
sampler's, not the engine's defaults (:data:`.engines.TARGET_ACCEPT` 0.85 and
300 tuning steps cost about half the ESS per gradient on the column file:
0.20–0.22 against 0.34–0.41 at 0.8 and 1000 steps, seeds 5 and 6; PyMC's
0.41). Means must agree within :data:`Z_FAIL` combined Monte Carlo errors
(each side's ESS), sds within the same in units of the sd's error
≈ sd/√(2 ESS), and our bulk ESS per gradient evaluation of the kept draws (the
sum of ``n_steps``) must be at least :data:`EFFICIENCY_FLOOR` times the
reference's. Cost: 17 s (column) and 26 s (slider) on the loaded two-core
machine; nutpie (its Numba compile 10–17 s a model) is ``slow``.
"""

import math
import warnings

import numpy as np
import pymc as pm
import pytest
from janssen.data import path
from janssen.inference.convergence import ess_bulk
from janssen.inference.engines import quiet_pymc, run_engine
from janssen.inference.loading import load_datasets
from janssen.models.scenes import build_model

#: Misses beyond this many combined Monte Carlo errors fail.
Z_FAIL = 4.0
#: Our min bulk ESS per gradient may fall this far under the reference's: bulk-ESS
#: estimates of 2 × 1000 draws scatter by ~10–15 % each, and the warm start's
#: shorter tuning leaves a less refined metric than the references' 1000 steps.
EFFICIENCY_FLOOR = 0.7
DRAWS, CHAINS, SEED = 1000, 2, 5
#: The references' default tuning length and target acceptance, given to ours too.
REFERENCE_TUNE, REFERENCE_TARGET = 1000, 0.8

FILES = {"column": "column_height_16um.csv", "slider_stickslip": "slider_stickslip.csv"}
#: nutpie (slow) also on the column stick-slip file: PyMC's own sampler took 558 s on it
#: (its jittered start and diagonal metric on the K·µs0–K·βs ridge), too long for a test.
NUTPIE_FILES = {**FILES, "stickslip": "stickslip.csv"}


def _spec(name):
    return build_model(load_datasets([path(NUTPIE_FILES[name])]))


def _moments(tree, names):
    post, out = tree["posterior"], {}
    for n in names:
        x = np.asarray(post[n], float)
        out[n] = (x.mean(), x.std(ddof=1), float(ess_bulk(x)))
    return out


def _efficiency(tree, moments):
    """Smallest bulk ESS over the parameters per gradient evaluation of the kept draws."""
    gradients = float(np.asarray(tree["sample_stats"]["n_steps"]).sum())
    return min(m[2] for m in moments.values()) / gradients


def _ours(spec):
    tree, _ = run_engine(spec.model, engine="nuts", draws=DRAWS, chains=CHAINS, seed=SEED,
                         initvals=spec.chain_initvals(CHAINS, SEED), tune=REFERENCE_TUNE,
                         target_accept=REFERENCE_TARGET)
    return tree


def _compare(spec, ours, theirs, label):
    # the reported parameters: a signed variable whose sign the model folds (the slider's
    # mirrored beta_s) has two mirror modes that a chain need not visit both of
    names = [n for n in spec.parameters if n in ours["posterior"] and n in theirs["posterior"]]
    a, b = _moments(ours, names), _moments(theirs, names)
    problems = []
    for n in names:
        (ma, sa, ea), (mb, sb, eb) = a[n], b[n]
        z_mean = (ma - mb) / math.sqrt(sa**2 / ea + sb**2 / eb)
        z_sd = (sa - sb) / math.sqrt(sa**2 / (2 * ea) + sb**2 / (2 * eb))
        if abs(z_mean) > Z_FAIL or abs(z_sd) > Z_FAIL:
            problems.append(f"{n}: mean {ma:.5g} vs {label}'s {mb:.5g} ({z_mean:+.1f} MCSE), "
                            f"sd {sa:.4g} vs {sb:.4g} ({z_sd:+.1f} MCSE)")
    assert not problems, "; ".join(problems)
    ours_eff, their_eff = _efficiency(ours, a), _efficiency(theirs, b)
    assert ours_eff >= EFFICIENCY_FLOOR * their_eff, (
        f"min bulk ESS per gradient {ours_eff:.4f} against {label}'s {their_eff:.4f} "
        f"(ratio {ours_eff / their_eff:.2f}, floor {EFFICIENCY_FLOOR})")
    return ours_eff / their_eff


@pytest.mark.parametrize("name", list(FILES))
def test_our_nuts_agrees_with_pymcs_own_nuts(name):
    spec = _spec(name)
    quiet_pymc()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        theirs = pm.sample(draws=DRAWS, tune=REFERENCE_TUNE, chains=CHAINS, cores=1,
                           random_seed=SEED, target_accept=REFERENCE_TARGET,
                           nuts_sampler="pymc", model=spec.model, progressbar=False,
                           compute_convergence_checks=False)
    _compare(spec, _ours(spec), theirs, "PyMC")


@pytest.mark.slow
@pytest.mark.parametrize("name", list(NUTPIE_FILES))
def test_our_nuts_agrees_with_nutpie(name):
    """nutpie through its engine (started about the Laplace mode, as ours).

    On data/stickslip.csv this failed (an xfail) while nutpie ignored the engine's
    ``init_mean``: its chains started at PyMC's support point, an F_min level of 0 N
    against the data's 6.92 N, and stayed there (f_min 0.0008 ± 0.001 N, 657
    divergences); started through ``initial_points`` it agrees with ours."""
    pytest.importorskip("nutpie")
    spec = _spec(name)
    theirs, _ = run_engine(spec.model, engine="nutpie", draws=DRAWS, chains=CHAINS, seed=SEED,
                           initvals=spec.chain_initvals(CHAINS, SEED), tune=REFERENCE_TUNE,
                           target_accept=REFERENCE_TARGET)
    _compare(spec, _ours(spec), theirs, "nutpie")
