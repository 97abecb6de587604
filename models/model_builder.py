"""Declaring a model's variables: priors, products ``K × µ``, starting points.

The scenes (:mod:`.scenes`, :mod:`.scene_stickslip`) declare every parameter
through one :class:`Builder` inside an active ``pm.Model``: a parameter from its
prior or fixed by ``--set`` (:meth:`Builder.plain`), a friction parameter that
enters a force only as ``K × µ`` sampled as the product (:meth:`Builder.times_k`,
the joint prior written in ``(K, z)``), a non-negative rate sampled as ``|s|``
(:func:`mirrored`) and the level of an AR(1) record (:func:`ar1_level`). The
builder records the priors used, the reported names and each free variable's
start and scale for the samplers.
"""

import math

import numpy as np

from .pooling import declare_plain, declare_product
from .priors import Prior, prior_for

__all__ = ["PRODUCTS", "Builder", "least_squares", "mirrored", "ar1_level", "frames_by_kind",
           "varies"]

#: Friction parameters that enter a force only as ``K × parameter``, and the
#: name of the sampled product.
PRODUCTS = {
    "mu_d_ref": "p",
    "b": "q_b",
    "c_rh": "q_rh",
    "mu_s0": "p_s0",
    "beta_s": "q_s",
    "c_rh_s": "q_rh_s",
    "c_rh_beta_s": "q_rh_beta_s",
    "b_col": "q_bcol",
    "mu_s_static": "p_static",
}


def frames_by_kind(datasets):
    """``{kind: one frame}``: the datasets of each kind concatenated."""
    # pandas (+0.3–0.7 s): the frames exist only once a CSV is read; janssen.models stays
    # NumPy-only on import (the bad-option exit of janssen fit reads no CSV)
    import pandas as pd

    kinds = {}
    for ds in datasets:
        kinds.setdefault(ds.kind, []).append(ds.frame)
    return {k: pd.concat(v, ignore_index=True) for k, v in kinds.items()}


def varies(frame, column) -> bool:
    """Whether ``column`` exists in ``frame`` with more than one distinct value."""
    return column in frame and frame[column].nunique(dropna=True) > 1


class Builder:
    """Declares the variables of one model (inside an active ``pm.Model``)."""

    def __init__(self, *, priors, fixed, initial, constants, observed_as_data=False,
                 pool=None):
        self.priors, self.fixed, self.initial = priors, fixed, initial
        self.constants = constants
        self.observed_as_data = observed_as_data
        self.used_priors: dict[str, Prior] = {}
        self.initvals: dict[str, float] = {}
        self.init_scales: dict[str, float] = {}
        self.reported: list[str] = []
        self.shared: dict = {}
        self.K = None
        # --pool (.pooling): the runs, each pooled parameter's vector of run values and a
        # pooled K's deviations log(K_r/K_pop)
        self.pool = pool
        self.run_values: dict = {}
        self.k_deviation = None

    def pooled(self, name) -> bool:
        """Whether ``name`` has one value per run (``--pool``)."""
        return self.pool is not None and name in self.pool.names and name not in self.fixed

    def plain(self, name):
        """A parameter sampled directly from its prior (or fixed)."""
        # PyMC at model build only: janssen check imports this module, builds none (pymc +1 s)
        import pymc as pm

        if name in self.fixed:
            return float(self.fixed[name])
        if self.pooled(name):
            return declare_plain(self, name)
        prior = prior_for(name, self.priors)
        self.used_priors[name] = prior
        self.reported.append(name)
        start = self.initial.get(name, prior.center())
        if prior.positive:
            start = max(start, 1e-3 * prior.scale())
        self.initvals[name] = start
        self.init_scales[name] = prior.scale()
        return getattr(pm, prior.dist)(name, **prior.args)

    def covariate(self, name, values):
        """A row covariate of the design as model data: the condition offsets
        ``log10(V/V_ref)`` and ``RH − RH_ref``, a column's heights, directions and
        stated relative scatter.

        ``pm.Data`` rather than a constant of the graph: the graph, its rewritten
        form on disk (:mod:`janssen.inference.compile_cache`, which keys shared
        variables by name and type, not value) and its Numba kernels are then the
        same whatever the references and the conditions. The gap's refits at
        another ``V_ref`` compile nothing new, and models of one structure with
        other velocities are one compiled model (:mod:`janssen.inference.reuse`
        swaps the data in). A number (a file without the column: the term
        vanishes) stays a number; values holding a NaN, which ``pm.Data`` refuses,
        stay a constant.
        """
        # PyMC at model build only: janssen check imports this module, builds none (pymc +1 s)
        import pymc as pm
        import pytensor.tensor as pt

        if np.ndim(values) == 0:
            return float(values)
        values = np.asarray(values, float)
        return pm.Data(name, values) if np.isfinite(values).all() else pt.as_tensor(values)

    def observation(self, name, values):
        """The observed values of ``name`` as given to its likelihood: ``pm.Data``
        (``<name>_observed``) when the model is built to be compiled once and fitted to
        other datasets of its design (``pm.set_data``: :mod:`janssen.inference.reuse`),
        else the array itself (a constant of the graph). Values holding a NaN, which
        ``pm.Data`` refuses, stay an array."""
        # PyMC at model build only: janssen check imports this module, builds none (pymc +1 s)
        import pymc as pm

        values = np.asarray(values, float)
        if self.observed_as_data and np.isfinite(values).all():
            return pm.Data(f"{name}_observed", values)
        return values

    def times_k(self, name):
        """``K × parameter`` sampled as the product (see the module docstring)."""
        # PyMC at model build only: janssen check imports this module, builds none (pymc +1 s)
        import pymc as pm
        import pytensor.tensor as pt

        product = PRODUCTS[name]
        K = self.K
        if name in self.fixed and product in self.fixed:
            raise ValueError(f"--set {name} and --set {product} (= K·{name}): give one")
        if product in self.fixed:
            # The product fixed: µ = z/K follows K, and the joint prior of (K, µ)
            # at this z is the conditional prior of K given z.
            z = float(self.fixed[product])
            if not isinstance(K, float):
                pm.Potential(f"prior_{name}", pm.logp(prior_for(name, self.priors).pymc_dist(),
                                                      z / K) - pt.log(K))
                pm.Deterministic(name, z / K)
                self.reported.append(name)
            return z
        if name in self.fixed:
            value = K * float(self.fixed[name])
            if not isinstance(K, float):
                self.reported.append(product)
                return pm.Deterministic(product, value)
            return value
        if self.pooled(name):
            return declare_product(self, name, product)
        prior = prior_for(name, self.priors)
        self.used_priors[name] = prior
        k_center = self.initial.get("K", prior_for("K", self.priors).center())
        start = self.initial.get(product, k_center * prior.center())
        # Flat priors need a starting point: the data-driven one, else the prior's centre.
        self.initvals[product] = max(start, 1e-6) if prior.positive else start
        self.init_scales[product] = k_center * prior.scale()
        z = pm.HalfFlat(product) if prior.positive else pm.Flat(product)
        mu = z / K
        # Joint prior of (K, µ) written in (K, z): π_µ(z/K) · |∂µ/∂z| = π_µ(z/K) / K.
        pm.Potential(f"prior_{name}", pm.logp(prior.pymc_dist(), mu) - pt.log(K))
        pm.Deterministic(name, mu)
        self.reported += [name, product] if product in ("p", "p_s0") else [name]
        return z


def least_squares(y, columns):
    """Coefficients of ``y ≈ Σ c_j · columns[j]`` (finite rows only)."""
    X = np.column_stack([np.broadcast_to(np.asarray(col, float), np.shape(y))
                         for col in columns])
    ok = np.isfinite(y) & np.all(np.isfinite(X), axis=1)
    if ok.sum() < len(columns):
        return None
    return np.linalg.lstsq(X[ok], np.asarray(y)[ok], rcond=None)[0]



def mirrored(builder, name):
    """A non-negative parameter sampled as ``|s|``, ``s`` free on the real line.

    Its prior ``π`` on ``[0, ∞)`` becomes ``π(|s|)/2`` on ``s`` (the same prior on
    ``|s|``; a half-normal is the normal's fold). Why not PyMC's log transform: the
    slider's ``βs`` on the real record is ``0.002 ± 0.002``, so ``log βs`` has a long
    prior-dominated tail towards 0 and, a few units up, a likelihood wall (``βs``
    of order 1 makes every stick time absurd); the step size adapted to the tail
    took trajectories into the wall: 28–61 divergences in 2 × 1000 draws, each with
    ``log βs`` jumping from −3 to +2 in one leapfrog step (diagnosed from PyMC's
    divergence points). On ``s`` the likelihood is near Gaussian and the fold at 0
    is a kink of bounded slope.
    """
    # PyMC at model build only: janssen check imports this module, builds none (pymc +1 s)
    import pymc as pm
    import pytensor.tensor as pt

    if name in builder.fixed:
        return float(builder.fixed[name])
    prior = prior_for(name, builder.priors)
    builder.used_priors[name] = prior
    signed = f"{name}_signed"
    s = pm.Flat(signed)
    value = pt.abs(s)
    pm.Potential(f"prior_{name}", pm.logp(prior.pymc_dist(), value) - math.log(2.0))
    builder.initvals[signed] = max(builder.initial.get(name, prior.center()), 1e-3 * prior.scale())
    builder.init_scales[signed] = prior.scale()
    builder.reported.append(name)
    return pm.Deterministic(name, value)


def ar1_level(builder, name, rho):
    """A positive level of an AR(1) record, sampled non-centred in ``ρ``.

    ``log level = c + w / (1 − ρ)`` with ``w`` free and ``c`` the data-driven
    start (the scene's initial values: the median ``F_max / F_N``). Why: with AR(1)
    innovations ``e_i = d_i − ρ d_{i−1}`` (``d`` the residual on ``log F_max``,
    which ``log µs0`` shifts nearly uniformly: βs is small) the level enters the
    likelihood through ``(1 − ρ)·log µs0``, so the posterior sd of ``log µs0``
    grows like ``1/(1 − ρ)``: a curved ``(µs0, ρ)`` posterior, min bulk ESS 119
    and R-hat 1.017 on the k = 168 record (seed 0, 2 × 1000 draws; 368–638 and
    ≤ 1.005 on seeds 0–2 with this). ``w = (1 − ρ)(log µs0 − c)`` is what the
    innovations measure (its posterior correlation with ρ −0.2). The prior stays
    the one of ``name``: ``π(µ) · |∂µ/∂w| = π(µ) · µ / (1 − ρ)``. Tried and worse
    (seed 2): scaling by the exact GLS precision ``√(n (1 − ρ)² + (1 − ρ²))``
    with the GLS mean as centre (ESS 225, one chain adapted a 20× smaller step).
    """
    # PyMC at model build only: janssen check imports this module, builds none (pymc +1 s)
    import pymc as pm
    import pytensor.tensor as pt

    if name in builder.fixed:
        return float(builder.fixed[name])
    prior = prior_for(name, builder.priors)
    builder.used_priors[name] = prior
    centre = math.log(max(builder.initial.get(name, prior.center()), 1e-3 * prior.scale()))
    free = f"{name}_ar1_level"
    w = pm.Flat(free)
    value = pt.exp(centre + w / (1.0 - rho))
    pm.Potential(f"prior_{name}", pm.logp(prior.pymc_dist(), value) + pt.log(value)
                 - pt.log(1.0 - rho))
    builder.initvals[free] = 0.0
    # (1 − ρ) times the relative spread of µs0: about a per cent.
    builder.init_scales[free] = 0.01
    builder.reported.append(name)
    return pm.Deterministic(name, value)
