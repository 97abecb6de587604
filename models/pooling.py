"""Partial pooling across runs (``--pool NAME``, DESIGN.md §8): which rows belong to which
run, and the declaration of a pooled parameter.

A *run* is a file, or one value of a file's ``run`` column (files that share a ``run``
value are one run: a column and a slider measured on the same day). A pooled parameter
``θ`` gets one value per run that holds it, drawn from a population:

- positive ``θ`` (levels, ``K``, ``βs``, noise terms): ``log θ_r ~ Normal(log m, s)``,
  ``m = NAME_pop_mean`` (the population median, with ``θ``'s own prior) and
  ``s = NAME_pop_sd`` (a relative spread: 0.05 is about 5 % from run to run);
- signed ``θ`` (the slopes ``b``, ``c_rh``...): ``θ_r ~ Normal(m, s)``, ``s`` in ``θ``'s
  units;

with ``s`` half-normal (:data:`.priors.POP_SD_PRIORS`). Every other parameter stays
shared.

Parameterisation, run by run (a partially non-centred model, Papaspiliopoulos, Roberts &
Sköld 2007). A run whose data pin its value weakly is non-centred, ``log θ_r = log m +
s·η_r``, ``η_r ~ Normal(0, 1)``: centred, ``θ_r`` and ``s`` would form the funnel that
gives divergences as ``s → 0``. A run whose data pin it more tightly than the runs spread
is centred, ``log θ_r ~ Normal(log m, s)`` sampled directly: non-centred, its ``η_r =
(log θ_r − log m)/s`` would be tied to ``s`` along a curved ridge. For the levels the
two precisions are estimated from the rows before sampling (:mod:`.pool_centring`, with
the measurements behind the rule); for the other parameters a run of
:data:`CENTRED_MIN_ROWS` rows or more is centred. Where every run of a positive level
(not ``K``) is centred, the population's centre is sampled relative to the runs
(:func:`_centre_from_runs`: with few runs ``(log m, s)`` is itself a funnel).

Friction levels that enter a force only as ``K × µ`` are sampled as products
(:mod:`.model_builder`): with ``K`` shared, ``log µ_r − log µ_pop = log z_r − log P``
(``z_r = K·µ_r``, ``P = K·µ_pop``), so the run values are ``z_r = P·exp(s·η_r)`` and the
population's product ``P`` is sampled with the joint prior of ``(K, µ_pop)`` written in
``(K, P)``: no ``(K, µ_pop)`` ridge. A pooled ``K`` (with its products shared) multiplies
every Janssen force's product by ``exp(s·η_r)``: the column sees only ``K_r·µ``.

No pooling (``mode="none"``, for ``--compare``): one value per run, each with ``θ``'s
own prior, no population.
"""

from dataclasses import dataclass, replace

import numpy as np

from .pool_centring import centred_by_precision
from .priors import pop_sd_prior, prior_for

__all__ = ["POOLABLE", "PARAMETER_KINDS", "CENTRED_MIN_ROWS", "CENTRING_BY_DATA", "RunPlan",
           "run_labels", "plan_pooling", "centred_where_pinned", "declare_plain",
           "declare_ar1_level", "declare_product", "k_run_factor", "run_values_at", "parse_pool"]

#: The kinds of rows each poolable parameter enters (its runs are the runs with such rows).
PARAMETER_KINDS = {
    "mu_d_ref": ("column",), "b": ("column",), "b_col": ("column",), "c_rh": ("column",),
    "sigma_column": ("column",),
    "mu_ref_slider": ("slider",), "b_slider": ("slider",), "c_rh_slider": ("slider",),
    "sigma_slider": ("slider",),
    "mu_s0": ("stickslip",), "beta_s": ("stickslip",), "c_rh_s": ("stickslip",),
    "sigma_stickslip": ("stickslip",), "sigma_f_min": ("stickslip",),
    "mu_s0_slider": ("slider_stickslip",),
    "mu_s_static": ("static_janssen", "tripod"), "sigma_tilt": ("tripod",),
    "sigma_static": ("static_janssen",),
    "K": ("column", "static_janssen"),
}

#: Parameters ``--pool`` accepts (where the model holds them): the friction levels,
#: ``K``, the noise terms and, when named, the slopes.
POOLABLE = tuple(PARAMETER_KINDS)

#: Rows from which a run of a parameter without a level inversion (a slope, a noise term,
#: a stick-slip level) is centred (module docstring): a guess, not a measurement; the
#: levels use :mod:`.pool_centring`.
CENTRED_MIN_ROWS = 10


@dataclass(frozen=True)
class RunPlan:
    """Which runs each pooled parameter spans, and each row's run.

    Attributes
    ----------
    names : tuple of str
        The pooled parameters.
    labels : tuple of str
        Every run, in the order of the files (a file's path, or a ``run`` value).
    rows : dict
        ``{kind: int array}``: each row's run (a position in ``labels``), rows in the
        order :func:`.model_builder.frames_by_kind` concatenates them.
    runs_of : dict
        ``{name: tuple of int}``: the runs (positions in ``labels``) holding ``name``.
    centred : dict
        ``{name: bool array}`` over ``runs_of[name]``: centred runs (module docstring).
    mode : str
        ``"partial"`` (a population) or ``"none"`` (each run on its own prior).
    """

    names: tuple
    labels: tuple
    rows: dict
    runs_of: dict
    centred: dict
    mode: str = "partial"

    def index(self, name, kind) -> np.ndarray:
        """Each ``kind`` row's position among the runs of ``name``."""
        position = {run: i for i, run in enumerate(self.runs_of[name])}
        return np.array([position[r] for r in self.rows[kind]], dtype=int)

    def run_labels(self, name) -> list:
        """The labels of the runs of ``name``, in order."""
        return [self.labels[r] for r in self.runs_of[name]]

    def with_mode(self, mode) -> "RunPlan":
        """The same runs under another ``mode``."""
        return RunPlan(self.names, self.labels, self.rows, self.runs_of, self.centred, mode)


def parse_pool(texts) -> tuple:
    """``--pool NAME[,NAME...]`` (repeatable) into a tuple of names, in order, once each."""
    names = [n.strip() for text in texts or () for n in text.split(",") if n.strip()]
    return tuple(dict.fromkeys(names))


def run_labels(dataset) -> np.ndarray:
    """Each row's run: the value of the ``run`` column, or (no column, or an empty cell)
    the file's path as given."""
    own = str(dataset.path)
    if "run" not in dataset.frame:
        return np.full(len(dataset.frame), own, dtype=object)
    values = dataset.frame["run"].astype(str).str.strip().to_numpy(dtype=object)
    return np.where(values == "", own, values)


def plan_pooling(datasets, names, held, *, fixed=(), products=(),
                 centred_min_rows=CENTRED_MIN_ROWS):
    """The :class:`RunPlan` of ``--pool names`` over ``datasets``, or a refusal.

    Parameters
    ----------
    datasets : list of Dataset
    names : iterable of str
        The parameters to pool.
    held : list of str
        The parameters the model holds (:func:`.scenes.held_parameters`).
    fixed : iterable of str
        Parameters fixed by ``--set`` (cannot be pooled).
    products : iterable of str
        The parameters sampled as products ``K × parameter``
        (:data:`.model_builder.PRODUCTS`): ``K`` is not pooled with one of them.
    centred_min_rows : int
        :data:`CENTRED_MIN_ROWS`.

    Returns
    -------
    RunPlan or None
        None when ``names`` is empty.

    Raises
    ------
    ValueError
        One line: a name the model does not hold or that is not poolable, a fixed one,
        a parameter held by fewer than two runs (pooling needs two; runs of other scenes
        do not hold it), ``K`` with stick-slip rows or with a pooled product.
    """
    names = tuple(names)
    if not names:
        return None
    per_dataset = [run_labels(ds) for ds in datasets]
    labels = tuple(dict.fromkeys(label for rows in per_dataset for label in rows))
    where = {label: i for i, label in enumerate(labels)}
    rows = {}
    for ds, runs in zip(datasets, per_dataset, strict=True):
        rows.setdefault(ds.kind, []).extend(where[r] for r in runs)
    rows = {kind: np.asarray(v, dtype=int) for kind, v in rows.items()}
    runs_of, centred = {}, {}
    for name in names:
        _check_poolable(name, held, fixed, rows, [n for n in names if n in products])
        kinds = [k for k in PARAMETER_KINDS[name] if k in rows]
        runs = sorted({int(r) for k in kinds for r in rows[k]})
        if len(runs) < 2:
            others = [label for i, label in enumerate(labels) if i not in runs]
            why = (f"; {', '.join(others)} hold no {'/'.join(PARAMETER_KINDS[name])} rows "
                   "(pool only what runs share)" if others else
                   " (give several files, or a run column)")
            raise ValueError(f"--pool {name}: one run holds it ({labels[runs[0]]}); "
                             f"pooling needs two or more{why}")
        counts = np.zeros(len(labels), dtype=int)
        for k in kinds:
            counts += np.bincount(rows[k], minlength=len(labels))
        runs_of[name] = tuple(runs)
        centred[name] = counts[runs] >= centred_min_rows
    return RunPlan(names, labels, rows, runs_of, centred)


#: The levels whose centring :mod:`.pool_centring` decides from the data.
CENTRING_BY_DATA = ("mu_d_ref", "mu_ref_slider", "mu_s_static", "K")


def centred_where_pinned(plan, frames, constants):
    """``plan`` with each level's runs centred where the data pin them more tightly than
    the runs spread (:func:`.pool_centring.centred_by_precision`; the first kind of the
    level with rows); the rows rule elsewhere."""
    centred = dict(plan.centred)
    for name in plan.names:
        kind = next((k for k in PARAMETER_KINDS[name] if k in plan.rows), None)
        if name in CENTRING_BY_DATA and kind is not None:
            decided = centred_by_precision(kind, frames[kind], plan.rows[kind],
                                           plan.runs_of[name], constants)
            centred[name] = centred[name] if decided is None else decided
    return replace(plan, centred=centred)


def _check_poolable(name, held, fixed, rows, pooled_products):
    if name not in held:
        raise ValueError(f"--pool {name}: not a parameter of this model (it holds "
                         f"{', '.join(held)})")
    if name not in PARAMETER_KINDS:
        raise ValueError(f"--pool {name}: not poolable (poolable: the levels, K, the noise "
                         f"terms and the slopes: {', '.join(POOLABLE)})")
    if name in fixed:
        raise ValueError(f"--pool {name} and --set {name}: a fixed parameter has no runs")
    if "wall_stress" in rows and name in ("K", "mu_d_ref", "b", "b_col", "c_rh"):
        # wall-stress rows share the column's K(V) and friction law (scene_wall_stress),
        # and the run plan indexes the column's rows only
        raise ValueError(f"--pool {name}: not with wall-stress files yet (their rows share "
                         "the column's K and friction law); fit them unpooled")
    if name == "K":
        if "stickslip" in rows:
            raise ValueError("--pool K: not with stick-slip rows (K enters their strength "
                             "and F_min level apart from K·µ); pool mu_s0 instead")
        if pooled_products:
            raise ValueError(f"--pool K with {', '.join(pooled_products)}: the forces see "
                             "only their product K·µ; pool one of them")


# ------------------------------------------------------------------ the declarations

def _record(builder, name, prior, start, scale):
    builder.used_priors[name] = prior
    builder.reported.append(name)
    builder.initvals[name] = start
    builder.init_scales[name] = scale


def _population_sd(builder, name):
    """``NAME_pop_sd``, half-normal (:data:`.priors.POP_SD_PRIORS`)."""
    # PyMC at model build only: janssen check imports this module, builds none (pymc +1 s)
    import pymc as pm

    prior, _ = pop_sd_prior(name)
    prior = builder.priors.get(f"{name}_pop_sd", prior)
    _record(builder, f"{name}_pop_sd", prior, prior.center(), prior.scale())
    return getattr(pm, prior.dist)(f"{name}_pop_sd", **prior.args)


def _deviations(builder, name, centre, s):
    """Each run's deviation from the population centre on the pooled scale (log or
    linear): ``s·η_r`` for a non-centred run, ``ℓ_r − centre`` with ``ℓ_r ~ Normal(centre,
    s)`` for a centred one (module docstring)."""
    # PyMC at model build only: janssen check imports this module, builds none (pymc +1 s)
    import pymc as pm
    import pytensor.tensor as pt

    mask = builder.pool.centred[name]
    out = pt.zeros(mask.size)
    loose, tight = np.flatnonzero(~mask), np.flatnonzero(mask)
    if loose.size:
        eta = pm.Normal(f"{name}_run_eta", 0.0, 1.0, shape=loose.size)
        out = pt.set_subtensor(out[loose], s * eta)
    if tight.size:
        ell = pm.Normal(f"{name}_run_centred", mu=centre, sigma=s, shape=tight.size)
        out = pt.set_subtensor(out[tight], ell - centre)
    return out


def _centre_from_runs(builder, name, s, start, log_prior_of_centre, ell=None):
    """``(c, ℓ)``: every run centred, the population's log centre ``c`` sampled relative
    to the runs, ``c = mean(ℓ) + (s/√R)·ξ``.

    Why: where the rows pin every run's ``ℓ_r = log θ_r``, ``c`` given the runs is
    ``Normal(mean ℓ, s/√R)``, and with few runs ``s`` is barely identified, so ``(c, s)``
    is itself a funnel (two slider runs, 2 × 1000 draws: 62 and 4 divergences with ``c``
    sampled directly). In ``ξ`` the conditional is ``Normal(0, 1)`` whatever ``s``. The
    joint density is the same: ``π(c) · Π Normal(ℓ_r | c, s)`` times the Jacobian
    ``∂c/∂ξ = s/√R``. ``log_prior_of_centre(c)`` is the population centre's prior on
    ``c`` (with its own Jacobian). ``ell``: the runs' ``log θ_r`` declared by the caller
    (:func:`declare_ar1_level`), else flat variables ``NAME_run_log``.
    """
    # PyMC at model build only: janssen check imports this module, builds none (pymc +1 s)
    import pymc as pm
    import pytensor.tensor as pt

    n_runs = len(builder.pool.runs_of[name])
    if ell is None:
        ell = pm.Flat(f"{name}_run_log", shape=n_runs)
        builder.initvals[f"{name}_run_log"] = np.full(n_runs, np.log(start))
        builder.init_scales[f"{name}_run_log"] = 0.05
    xi = pm.Flat(f"{name}_pop_offset")
    builder.initvals[f"{name}_pop_offset"], builder.init_scales[f"{name}_pop_offset"] = 0.0, 1.0
    c = ell.mean() + s / np.sqrt(n_runs) * xi
    pm.Potential(f"{name}_runs_given_population",
                 pm.logp(pm.Normal.dist(c, s), ell).sum() + pt.log(s) - 0.5 * np.log(n_runs))
    pm.Potential(f"prior_{name}_pop_mean", log_prior_of_centre(c))
    return c, ell


def _at_rows(builder, name, values, kind=None):
    """Run values at the rows of ``kind`` (the parameter's first kind in the data)."""
    kind = kind or next(k for k in PARAMETER_KINDS[name] if k in builder.pool.rows)
    return values[builder.pool.index(name, kind)]


def declare_plain(builder, name):
    """A pooled parameter sampled directly: the run values at the rows it enters.

    Declares ``NAME_pop_mean`` (``NAME``'s prior), ``NAME_pop_sd`` and the run values
    ``NAME`` (a vector over its runs); under ``mode="none"`` the run values alone, each
    on ``NAME``'s prior. ``K`` returns its population median (the forces see the run
    factor through :func:`k_run_factor`).
    """
    # PyMC at model build only: janssen check imports this module, builds none (pymc +1 s)
    import pymc as pm
    import pytensor.tensor as pt

    prior = prior_for(name, builder.priors)
    n_runs = len(builder.pool.runs_of[name])
    start = builder.initial.get(name, prior.center())
    if prior.positive:
        start = max(start, 1e-3 * prior.scale())
    if builder.pool.mode == "none":
        builder.used_priors[name] = prior
        builder.initvals[name] = np.full(n_runs, start)
        builder.init_scales[name] = prior.scale()
        values = getattr(pm, prior.dist)(name, **prior.args, shape=n_runs)
        builder.run_values[name] = values
        return _at_rows(builder, name, values)
    # (not K: its population median also scales every product K·µ, and sampled relative
    # to the runs it slid along them with the products, 29 divergences on four column
    # runs against 0)
    if prior.positive and builder.pool.centred[name].all() and name != "K":
        s = _population_sd(builder, name)
        # m = exp(c): the prior of m on c, with the Jacobian dm/dc = m
        c, ell = _centre_from_runs(builder, name, s, start,
                                   lambda c: pm.logp(prior.pymc_dist(), pt.exp(c)) + c)
        builder.used_priors[f"{name}_pop_mean"] = prior
        builder.reported.insert(len(builder.reported) - 1, f"{name}_pop_mean")
        m = pm.Deterministic(f"{name}_pop_mean", pt.exp(c))
        values = pt.exp(ell)
    elif prior.positive:
        _record(builder, f"{name}_pop_mean", prior, start, prior.scale())
        m = getattr(pm, prior.dist)(f"{name}_pop_mean", **prior.args)
        s = _population_sd(builder, name)
        values = pt.exp(pt.log(m) + _deviations(builder, name, pt.log(m), s))
    else:
        _record(builder, f"{name}_pop_mean", prior, start, prior.scale())
        m = getattr(pm, prior.dist)(f"{name}_pop_mean", **prior.args)
        s = _population_sd(builder, name)
        values = m + _deviations(builder, name, m, s)
    pm.Deterministic(name, values)
    builder.run_values[name] = values
    if name == "K":
        builder.k_deviation = pt.log(values) - pt.log(m)
        return m
    return _at_rows(builder, name, values)


def declare_ar1_level(builder, name, rho):
    """A pooled positive level of AR(1) records (``mu_s0_slider`` beside
    ``rho_slider_stickslip``): the run values at the rows it enters.

    Each run's ``log θ_r = c₀ + w_r / (1 − ρ)`` with ``w_r`` free (``NAME_run_ar1_level``),
    as :func:`.model_builder.ar1_level` samples one record's level and for its reason: the
    innovations pin ``(1 − ρ)·log θ_r``, so ``log θ_r`` itself spreads like ``1/(1 − ρ)``
    along a curved ridge in ``ρ``. The Jacobian ``∂ log θ_r / ∂ w_r = 1/(1 − ρ)`` enters
    per run. The population is then that of a centred run set (:func:`_centre_from_runs`:
    ``c`` relative to the runs, the records each holding tens of cycles); under
    ``mode="none"`` each run has ``NAME``'s own prior.
    """
    # PyMC at model build only: janssen check imports this module, builds none (pymc +1 s)
    import pymc as pm
    import pytensor.tensor as pt

    prior = prior_for(name, builder.priors)
    n_runs = len(builder.pool.runs_of[name])
    start = max(builder.initial.get(name, prior.center()), 1e-3 * prior.scale())
    free = f"{name}_run_ar1_level"
    w = pm.Flat(free, shape=n_runs)
    builder.initvals[free] = np.zeros(n_runs)
    builder.init_scales[free] = 0.01  # (1 − ρ) times a level's relative spread: ~1 %
    ell = np.log(start) + w / (1.0 - rho)
    pm.Potential(f"{name}_run_ar1_jacobian", -n_runs * pt.log(1.0 - rho))
    builder.used_priors[name] = prior
    if builder.pool.mode == "none":
        # each run on NAME's prior, on log θ_r (Jacobian dθ/dℓ = θ)
        pm.Potential(f"prior_{name}",
                     (pm.logp(prior.pymc_dist(), pt.exp(ell)) + ell).sum())
    else:
        s = _population_sd(builder, name)
        c, _ = _centre_from_runs(builder, name, s, start,
                                 lambda c: pm.logp(prior.pymc_dist(), pt.exp(c)) + c, ell=ell)
        builder.used_priors[f"{name}_pop_mean"] = prior
        builder.reported.insert(len(builder.reported) - 1, f"{name}_pop_mean")
        pm.Deterministic(f"{name}_pop_mean", pt.exp(c))
    values = pm.Deterministic(name, pt.exp(ell))
    builder.run_values[name] = values
    return _at_rows(builder, name, values)


def declare_product(builder, name, product, *, offset=0.0):
    """A pooled friction parameter that enters a force as ``K × NAME``: the run products
    ``z_r`` at the rows it enters (module docstring), ``NAME = z_r/K − offset`` reported
    per run.

    The population's product ``P = K·NAME_pop_mean`` is sampled with the joint prior of
    ``(K, NAME_pop_mean)`` written in ``(K, P)`` (Jacobian ``1/K``), as
    :meth:`.model_builder.Builder.times_k` samples an unpooled one; ``product`` is the
    product's name (``p`` for ``mu_d_ref``). ``offset`` moves the *reported* level only:
    under K_moves the column's level is sampled (prior and population) at K(V)'s anchor,
    ``µ_a = z/K_dyn``, and reported at V_ref, ``µ_ref = µ_a − b_slider·log10(V_a/V_ref)``
    (:func:`.scenes._k_moves_product`); the population median is moved alike (a shift
    keeps a median, not the log-scale spread, which stays the one of ``µ_a``).
    """
    # PyMC at model build only: janssen check imports this module, builds none (pymc +1 s)
    import pymc as pm
    import pytensor.tensor as pt

    K = builder.K
    prior = prior_for(name, builder.priors)
    n_runs = len(builder.pool.runs_of[name])
    k_center = builder.initial.get("K", prior_for("K", builder.priors).center())
    start = builder.initial.get(product, k_center * prior.center())
    start = max(start, 1e-6) if prior.positive else start
    flat = pm.HalfFlat if prior.positive else pm.Flat
    builder.used_priors[name] = prior
    if builder.pool.mode == "none":
        builder.initvals[f"{product}_runs"] = np.full(n_runs, start)
        builder.init_scales[f"{product}_runs"] = k_center * prior.scale()
        z = flat(f"{product}_runs", shape=n_runs)
        pm.Potential(f"prior_{name}", (pm.logp(prior.pymc_dist(), z / K) - pt.log(K)).sum())
    elif prior.positive and builder.pool.centred[name].all():
        s = _population_sd(builder, name)
        # P = exp(c): the joint prior of (K, µ_pop) in (K, P), with dP/dc = P
        c, ell = _centre_from_runs(
            builder, name, s, start,
            lambda c: pm.logp(prior.pymc_dist(), pt.exp(c) / K) - pt.log(K) + c)
        pm.Deterministic(f"{name}_pop_mean", pt.exp(c) / K - offset)
        builder.reported.insert(len(builder.reported) - 1, f"{name}_pop_mean")
        z = pt.exp(ell)
    else:
        pop = f"{product}_pop_mean"
        builder.initvals[pop] = start
        builder.init_scales[pop] = k_center * prior.scale()
        P = flat(pop)
        pm.Potential(f"prior_{name}_pop_mean", pm.logp(prior.pymc_dist(), P / K) - pt.log(K))
        pm.Deterministic(f"{name}_pop_mean", P / K - offset)
        builder.reported.append(f"{name}_pop_mean")
        s = _population_sd(builder, name)
        if prior.positive:
            # log z_r − log P = log µ_r − log µ_pop: the deviations of log µ
            z = pt.exp(pt.log(P) + _deviations(builder, name, pt.log(P), s))
        else:
            z = P + K * _deviations(builder, name, P / K, s)
    builder.run_values[name] = pm.Deterministic(name, z / K - offset)
    return _at_rows(builder, name, z)


def run_values_at(builder, name, kind):
    """The run values of a pooled ``name`` at the rows of ``kind`` (a tripod's µs when
    static Janssen rows declared it as a product)."""
    return _at_rows(builder, name, builder.run_values[name], kind)


def k_run_factor(builder, kind):
    """``K_r / K_pop`` at the rows of ``kind`` (a pooled ``K``), else 1.0."""
    # PyTensor at model build only (pytensor.tensor +0.2 s): janssen check builds none
    import pytensor.tensor as pt

    if builder.k_deviation is None or kind not in builder.pool.rows:
        return 1.0
    return pt.exp(builder.k_deviation)[builder.pool.index("K", kind)]
