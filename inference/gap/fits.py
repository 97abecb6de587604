"""The three fits of the gap, and what is computed from a set of them.

:func:`compile_laws` builds and compiles each law once (each model gets the
priors and fixed values of the parameters it holds); :func:`fit_laws`
samples them (a sensitivity refit samples the same compiled models under
other prior widths or anchors, :mod:`.compiled`); :func:`evaluate_laws`
gives their LOO, comparison, the gap quantities (delta_b, b_slider, b_col,
κ) and the findings of :func:`.compare.decide`.
"""

import xarray as xr
from janssen.models.scenes import PRODUCTS, held_parameters

from ..errors import UsageError
from ..summary import summarize
from .column import parameter_draws
from .compare import compare_models, decide
from .compiled import compile_law, sample_law, use_datasets
from .data import GAP_LAWS
from .loo import joint_loo
from .wall import one_wall_law

__all__ = ["check_names", "compile_laws", "fit_laws", "evaluate_laws", "gap_quantities"]


def _for_law(values, held, products=()):
    return {k: v for k, v in values.items() if k in held or k in products
            or k.removesuffix("_pop_sd").removesuffix("_pop_mean") in held}


def check_names(datasets, priors, fixed, pool=()):
    """``{law: held parameters}``; a one-line UsageError for a ``--prior`` or ``--set`` of a
    name no law holds (``NAME_pop_mean`` / ``NAME_pop_sd`` of a ``pool`` name is held)."""
    held = {law: held_parameters(datasets, column_law=law) for law in GAP_LAWS}
    every = set().union(*held.values())
    population = {f"{n}_{part}" for n in pool for part in ("pop_mean", "pop_sd")}
    for name in priors:
        if name not in every and name not in population:
            raise UsageError(f"--prior {name}: not a parameter of the gap models (they hold "
                             f"{', '.join(sorted(every))})")
    for name in fixed:
        if name not in every and name not in PRODUCTS.values():
            raise UsageError(f"--set {name}: not a parameter of the gap models (they hold "
                             f"{', '.join(sorted(every))})")
    return held


def _summary_of(draws, name, ci_prob):
    tree = xr.DataTree.from_dict({"posterior": xr.Dataset({name: draws})})
    return summarize(tree, [name], ci_prob=ci_prob)[name]


def _quantity(fit, name, ci_prob):
    """Posterior summary of ``name``, or a point summary if it was fixed."""
    if name in fit.summary:
        return fit.summary[name]
    value = float(fit.spec.fixed.get(name, 0.0))
    return {"mean": value, "sd": 0.0, "ci_low": value, "ci_high": value, "ess_bulk": None,
            "r_hat": None, "fixed": True}


def gap_quantities(fits, ci_prob):
    f = fits["mu_differs"]
    post, fixed = f.tree["posterior"], f.spec.fixed
    if "b_col" in post or "b_slider" in post:
        delta_b = _summary_of(parameter_draws(post, fixed, "b_slider")
                              - parameter_draws(post, fixed, "b_col"), "delta_b", ci_prob)
    else:
        value = float(fixed.get("b_slider", 0.0)) - float(fixed.get("b_col", 0.0))
        delta_b = {"mean": value, "sd": 0.0, "ci_low": value, "ci_high": value,
                   "ess_bulk": None, "r_hat": None, "fixed": True}
    return (delta_b, _quantity(f, "b_slider", ci_prob), _quantity(f, "b_col", ci_prob),
            _quantity(fits["K_moves"], "kappa", ci_prob))


def compile_laws(datasets, laws, held, priors, fixed, constants, *, compiled=None, pool=()):
    """``{law: CompiledLaw}``: each law's model built and compiled once.

    ``compiled``, laws compiled for another dataset of the same design (the
    simulation study's), takes these datasets' observations instead
    (:func:`.compiled.use_datasets`: no compilation); their priors, fixed
    values, constants and pooled names must be these. ``pool``: the parameters with
    one value per run (:mod:`.pooling`), in each law that holds them."""
    kw = {law: {"priors": _for_law(priors, held[law]),
                "fixed": _for_law(fixed, held[law], _product_names()), "constants": constants,
                "pool": tuple(n for n in pool if n in held[law])}
          for law in laws}
    if compiled is not None:
        for law in laws:
            if {"pool": (), **compiled[law].settings} != kw[law]:
                raise ValueError(f"{law}: compiled with other priors, fixed values, "
                                 "constants or pooled names")
        return {law: use_datasets(compiled[law], datasets) for law in laws}
    return {law: compile_law(datasets, law, **kw[law]) for law in laws}


def fit_laws(compiled, laws, kw, *, prior_scales=None, anchor_decades=None):
    """Sample the compiled ``laws`` (``kw``: engine, draws, tune, chains, seed, ci_prob)."""
    return {law: sample_law(compiled[law], **kw, prior_scales=prior_scales,
                            anchor_decades=anchor_decades if law == "K_moves" else None)
            for law in laws}


def _product_names():
    return tuple(PRODUCTS.values())


def evaluate_laws(fits, loo_cache, ci_prob, moment_match, *, static_from_data=True,
                  compiled=None):
    """LOO, comparison, gap quantities and findings of a set of fits (with the
    one-wall-law reading of :func:`.wall.one_wall_law` in ``findings``).

    ``compiled`` (``{law: CompiledLaw}``, the laws the fits were sampled
    with) lends LOO's moment matching its compiled functions."""
    elpds, infos = {}, {}
    for law in GAP_LAWS:
        # Reuse the LOO of a fit already evaluated (the base fits, in the sensitivity
        # runs); the cache holds the fit itself, so its id cannot be reused meanwhile.
        cached = loo_cache.get(law)
        if cached is None or cached[0] is not fits[law]:
            cached = (fits[law], *joint_loo(fits[law], moment_match=moment_match,
                                            compiled=(compiled or {}).get(law)))
            loo_cache.setdefault(law, cached)
        _, elpds[law], info = cached
        infos[law] = dict(info)
    differences = compare_models(elpds, infos)
    delta_b, b_slider, b_col, kappa = gap_quantities(fits, ci_prob)
    wall, _ = one_wall_law(fits["mu_differs"], ci_prob=ci_prob,
                           static_from_data=static_from_data)
    # wall-stress data measure the flowing K (models.scene_wall_stress)
    k_in_flow = "obs_wall_stress" in fits["mu_differs"].spec.observed
    return (infos, differences, (delta_b, b_slider, b_col, kappa),
            decide(delta_b, differences, wall, k_in_flow=k_in_flow))
