"""``janssen simulate SCENE --design D.csv --set NAME=V --pool NAME=SD``: runs around a value.

The design's ``run`` column groups its rows into runs; each run gets its own value of
each pooled ``NAME``, drawn from the population the fit assumes
(:mod:`janssen.models.pooling`): ``V·exp(SD·z)`` for a positive parameter (``V`` the
population median, ``SD`` the sd of ``log NAME``, a relative spread) and ``V + SD·z``
for a signed one, ``z ~ Normal(0, 1)``, one per run in the order the runs first appear.
Each run is then simulated as its own design (:func:`..simulation.simulate`), its noise
seeded by ``(seed, run)``, and the rows are written back in the design's order.
"""

import numpy as np

from ..errors import InputError, UsageError

__all__ = ["parse_pool_settings", "simulate_runs"]


def parse_pool_settings(texts) -> dict:
    """``--pool NAME=SD`` texts into ``{NAME: SD}`` (SD ≥ 0, finite)."""
    out = {}
    for text in texts or ():
        name, sep, value = text.partition("=")
        try:
            sd = float(value)
        except ValueError:
            sd = float("nan")
        if not sep or not name.strip() or not (np.isfinite(sd) and sd >= 0):
            raise UsageError(f"--pool {text!r}: expected NAME=SD with SD >= 0, e.g. "
                             "--pool mu_ref_slider=0.05")
        out[name.strip()] = sd
    return out


def simulate_runs(simulate, scene, design, *, params, pool, noise_rel, seed, constants):
    """The scene simulated run by run, each with its own pooled values.

    Parameters
    ----------
    simulate : callable
        :func:`..simulation.simulate`.
    scene, design, params, noise_rel, seed, constants
        As :func:`..simulation.simulate`.
    pool : dict
        ``{NAME: SD}`` (:func:`parse_pool_settings`).

    Returns
    -------
    result : DataFrame
        The simulated rows, in the design's order.
    levels : dict
        ``{run: {NAME: value drawn}}``.

    Raises
    ------
    InputError
        A design without a ``run`` column, a pooled name not given by ``--set``.
    """
    # the parameter's prior says its sign (NumPy only); pandas: the design is a frame
    import pandas as pd
    from janssen.models.priors import prior_for

    if "run" not in design.columns:
        raise InputError("--pool needs a run column in the design (the runs to draw "
                         "levels for)", file=design.attrs.get("file"))
    missing = [n for n in pool if n not in params]
    if missing:
        raise UsageError(f"--pool {', '.join(missing)}: give the population value with "
                         f"--set {missing[0]}=VALUE")
    runs = design["run"].astype(str).str.strip()
    labels = list(dict.fromkeys(runs))
    rng = np.random.default_rng([int(seed), 0x9001])
    levels, parts = {}, []
    for i, label in enumerate(labels):
        z = rng.standard_normal(len(pool))
        own = {n: (params[n] * float(np.exp(sd * zi)) if prior_for(n).positive
                   else params[n] + sd * zi) for (n, sd), zi in zip(pool.items(), z, strict=True)}
        levels[label] = own
        rows = design[(runs == label).to_numpy()]
        rows.attrs = dict(design.attrs)
        run_seed = int(np.random.SeedSequence([int(seed), i]).generate_state(1)[0])
        part = simulate(scene, rows, params={**params, **own}, noise_rel=noise_rel,
                        seed=run_seed, constants=constants)
        part.index = rows.index
        parts.append(part)
    result = pd.concat(parts).loc[design.index].reset_index(drop=True)
    return result, levels
