"""Compile once, fit many: one compiled model per model structure, the data swapped in.

Simulation-based calibration, the benchmark, the tests and a notebook fit many
datasets that share one design: the same rows, covariates and priors, other
observed values. :func:`janssen.models.scenes.build_model` builds a fresh PyMC
model for each (cheap: no compilation); compiling its ``logp, ∇logp`` and its
posterior-predictive function costs far more than sampling it.

:func:`compiled_spec` keeps, per thread, a few *compiled models*. The first
model of a structure, built with its observations as ``pm.Data``
(``build_model(..., observed_as_data=True)``), becomes the template: PyMC's
``freeze_model`` copies it into a model whose compiled functions PyMC caches
(the forward-sampling function of ``pm.sample_posterior_predictive``, the
initial point, ``compile_fn``), and its ``logp, ∇logp`` is compiled once
(:func:`.unconstrained.logp_dlogp`). A later model of the same structure is not
compiled: its data (observations, covariates, values derived from them) go into
the template through ``pm.set_data``, and the spec returned is the new one (its
data, start values and reports) with the template's model. The new model itself
is never changed, so a :class:`~.fitting.FitResult` that keeps it keeps its own
data whatever is fitted next.

"Same structure" is checked, never assumed: the new model's log density
and its reported outputs (free variables and deterministics, in terms of
the value variables) must be the same computation as the template's
(:func:`pytensor.graph.basic.equal_computations`) once each model's ``pm.Data``
variables (of the same names and types) are identified with the other's. The
data are the observations, values computed from them (the stick-slip rows'
inverted ``K·µs``) and the outcomes a design does not fix: which rows stick, as
index arrays of no fixed length (:func:`janssen.models.scene_stickslip.column_stickslip`),
so that the lengths of the observations may differ too. The rows' covariates,
the condition offsets log10(V/V_ref) and RH − RH_ref and a column's heights,
directions and stated scatter, are data as well
(:meth:`janssen.models.model_builder.Builder.covariate`): other velocities,
humidities or heights, or another V_ref, are the same compiled model. Any
difference in a prior hyperparameter or a fixed value compiles a model of its
own, and so does one in the parameters held (a dataset whose rows all stick, or
none). Data that ``freeze_model`` turns into constants (those a free variable
depends on) must hold the same values. Models holding shared settings of their own
(``spec.shared``: the gap's K(V) anchor), or an observation that is not data, are
never reused here (:mod:`.gap.compiled` handles the gap's).

A reused compiled model gives exactly the fresh build's result for the same
data and seed (``tests/inference/test_reuse.py``): the same graph, the same values.
"""

import contextlib
import dataclasses
import threading
import weakref
from dataclasses import dataclass, field

import numpy as np

__all__ = ["CompiledModel", "compile_model", "same_structure", "compiled_spec", "MAX_MODELS",
           "clear", "across_fits", "in_fits", "reusable",
           "add_log_likelihood", "add_posterior_predictive", "predictive_in_one_call"]

#: Compiled models kept per thread (least recently used dropped first). Before the
#: column's sticking rows were data, a stick-slip SBC of 100 simulations drew 14
#: distinct models (seed 0), 25 compiles with 8 kept, 14 with 16.
MAX_MODELS = 16

_LOCAL = threading.local()
#: Whether :func:`janssen.inference.fitting.fit` reuses compiled models (:func:`across_fits`).
_IN_FITS = [True]


@dataclass
class CompiledModel:
    """A template model, frozen, with its compiled ``logp, ∇logp``.

    Attributes
    ----------
    spec : ModelSpec
        The spec the template was built from (its own model, never changed).
    model : pymc.model.core.FrozenModel
        ``freeze_model`` of the spec's model: what every spec served is fitted on.
    fn : pytensor Function
        Compiled ``x ↦ [logp, ∇logp]`` of ``model`` (:func:`.unconstrained.logp_dlogp`).
    signature : tuple
        ``(outputs, observed values, inputs)`` of the template as built, for
        :func:`same_structure`.
    frozen : dict
        ``pm.Data`` name → value of the data ``freeze_model`` made constants (a
        free variable depends on them): a spec served must hold the same.
    fits : int
        Specs served (the first included).
    """

    spec: object
    model: object
    fn: object
    signature: tuple
    frozen: dict = field(default_factory=dict)
    fits: int = 0
    names: tuple = field(default_factory=tuple)


def _signature(model):
    """The graphs that must agree for two models to share a compiled function.

    The model as built (its random variables, potentials and deterministics)
    and the constrained values in terms of the value variables (which carry
    the transforms) determine the log density up to the observed values.
    Its random generators are identified in graph order. ``model.logp()``
    itself would do too, but costs ~0.4 s to build (PyMC's logp rewrites).
    """
    # local: PyTensor (and PyMC, through .unconstrained) only once a fit compiles;
    # fitting imports this module at its top and janssen check imports fitting
    from pytensor.graph.traversal import graph_inputs
    from pytensor.tensor.random.type import RandomType

    outputs = [*model.free_RVs, *model.observed_RVs, *model.potentials,
               *model.deterministics, *model.unobserved_value_vars]
    rngs = [v for v in graph_inputs(outputs) if isinstance(v.type, RandomType)]
    observed = [model.rvs_to_values[rv] for rv in model.observed_RVs]
    return outputs, observed, [*model.value_vars, *rngs, *model.data_vars]


def _names(spec):
    model = spec.model
    transforms = tuple(type(model.rvs_to_transforms.get(rv)).__name__ for rv in model.free_RVs)
    # A pm.Data variable's type, not its value's shape: data of no fixed length (the rows
    # of a branch that stick) may differ in length between the models of one compiled model
    data = tuple((d.name, d.type) for d in model.data_vars)
    return (tuple(v.name for v in model.value_vars),
            tuple(rv.name for rv in model.observed_RVs), transforms,
            tuple(v.name for v in model.unobserved_value_vars), tuple(spec.parameters), data)


def reusable(spec) -> bool:
    """Whether ``spec``'s model can serve other datasets: every observation is ``pm.Data``
    (``build_model(..., observed_as_data=True)``) and it holds no settings of its own."""
    # local: PyTensor only once a fit compiles (fitting imports this module at its top,
    # and janssen check imports fitting)
    from pytensor.compile.sharedvalue import SharedVariable

    model = spec.model
    return not spec.shared and all(isinstance(model.rvs_to_values[rv], SharedVariable)
                                   for rv in model.observed_RVs)


def same_structure(cm: CompiledModel, spec, names=None) -> bool:
    """Whether ``spec``'s model is ``cm``'s template up to its data.

    ``names`` is ``_names(spec)`` when the caller has it: it costs ~25 ms (PyMC's
    ``unobserved_value_vars``), and :func:`compiled_spec` compares one spec with up to
    :data:`MAX_MODELS` templates (cProfile, 30 stick-slip SBC simulations: 6 s of 80
    went to recomputing it for each template)."""
    # local: PyTensor (and PyMC, through .unconstrained) only once a fit compiles;
    # fitting imports this module at its top and janssen check imports fitting
    from pytensor.graph.basic import equal_computations

    if not reusable(spec) or (_names(spec) if names is None else names) != cm.names:
        return False
    values = {d.name: d.get_value() for d in spec.model.data_vars}
    if any(not np.array_equal(values[name], value) for name, value in cm.frozen.items()):
        return False
    outputs, observed, inputs = _signature(spec.model)
    ref_outputs, ref_observed, ref_inputs = cm.signature
    # The observed values' lengths may differ (pm.Data are of no fixed length): where a
    # length is part of the model it is in the graph that is compared
    if len(outputs) != len(ref_outputs) or len(inputs) != len(ref_inputs) or any(
            (a.type.dtype, a.type.ndim) != (b.type.dtype, b.type.ndim)
            for a, b in zip(observed, ref_observed, strict=True)):
        return False
    return equal_computations(outputs, ref_outputs, in_xs=inputs, in_ys=ref_inputs)


def compile_model(spec, names=None) -> CompiledModel:
    """Make ``spec``'s model a template: frozen (``freeze_model``), ``logp, ∇logp``
    compiled. ``spec`` itself is not changed. ``names`` is ``_names(spec)`` when the
    caller has computed it.

    Raises
    ------
    ValueError
        If the spec cannot serve other datasets (:func:`reusable`).
    """
    # local: PyMC (and PyTensor, .unconstrained) only once a fit compiles; fitting
    # imports this module at its top and janssen check imports fitting
    from pymc.model.transform.optimization import freeze_model

    from .unconstrained import logp_dlogp

    if not reusable(spec):
        raise ValueError("a model with constant observations or settings of its own "
                         "cannot serve other datasets")
    frozen = freeze_model(spec.model)
    updatable = {d.name for d in frozen.data_vars}
    constants = {d.name: np.array(d.get_value()) for d in spec.model.data_vars
                 if d.name not in updatable}
    return CompiledModel(spec=spec, model=frozen, fn=logp_dlogp(frozen),
                         signature=_signature(spec.model), frozen=constants,
                         names=_names(spec) if names is None else names)


def _use(cm: CompiledModel, spec):
    """``spec`` fitted through ``cm``: its data in the template (``pm.set_data``)."""
    # pm.Data: observations, covariates, values derived from the data, the rows of a branch
    updatable = {d.name for d in cm.model.data_vars}
    for data in spec.model.data_vars:
        if data.name in updatable:
            cm.model.set_data(data.name, data.get_value())
    cm.fits += 1
    return dataclasses.replace(spec, model=cm.model)


def _cache() -> list:
    if not hasattr(_LOCAL, "models"):
        _LOCAL.models = []
    return _LOCAL.models


def compiled_spec(spec):
    """``(spec, fn)`` to fit: a compiled template reused where the structure allows.

    Parameters
    ----------
    spec : ModelSpec
        A freshly built spec (:func:`janssen.models.scenes.build_model`, with
        ``observed_as_data=True`` to be reusable).

    Returns
    -------
    spec : ModelSpec
        ``spec`` with the model of a template of its structure (frozen), which now
        holds ``spec``'s data; ``spec`` itself (its own model) when it cannot be
        reused (:func:`reusable`).
    fn : pytensor Function
        The compiled ``logp, ∇logp`` of that model (``fn=`` of the NUTS and
        Laplace engines).

    Notes
    -----
    The template holds the data of the last spec served: fit one spec before asking
    for the next (within a thread). The specs given are never changed.
    """
    models = _cache()
    if not reusable(spec):  # compiled for this spec, not kept
        # local: PyMC and PyTensor (.unconstrained) only once a fit compiles
        from .unconstrained import logp_dlogp

        return spec, logp_dlogp(spec.model)
    names = _names(spec)
    for i, cm in enumerate(models):
        if same_structure(cm, spec, names):
            models.append(models.pop(i))  # most recently used last
            return _use(cm, spec), cm.fn
    cm = compile_model(spec, names)
    models.append(cm)
    del models[:-MAX_MODELS]
    return _use(cm, spec), cm.fn


def clear():
    """Forget this thread's compiled models."""
    _cache().clear()


@contextlib.contextmanager
def across_fits(on=True):
    """Within the block, :func:`janssen.inference.fitting.fit` reuses compiled models
    (``on``, the default outside it too) or compiles each fit's own (``on=False``).

    A kept :class:`~.fitting.FitResult` is the same either way: its spec keeps its own
    model and data, and its tree holds copies of what was fitted.
    """
    before = _IN_FITS[0]
    _IN_FITS[0] = on
    try:
        yield
    finally:
        _IN_FITS[0] = before


def in_fits() -> bool:
    """Whether :func:`.fitting.fit` reuses compiled models (:func:`across_fits`)."""
    return _IN_FITS[0]


_LOG_LIKELIHOOD = weakref.WeakKeyDictionary()


def _log_likelihood_function(model):
    """PyMC's ``compute_log_likelihood`` function of ``model``, compiled once a model:
    the pointwise log density of the observed variables at the constrained values."""
    # local: PyMC only once a fit runs (see compile_model)
    from pymc.backends.arviz import coords_and_dims_for_inferencedata
    from pymc.model.transform.conditioning import remove_value_transforms
    from pymc.pytensorf import PointFunc

    from .compile_cache import compile_function

    if model not in _LOG_LIKELIHOOD:
        umodel = remove_value_transforms(model)
        observed = list(umodel.observed_RVs)
        # what umodel.compile_fn compiles, through the on-disk cache
        fn = PointFunc(compile_function(umodel.value_vars,
                                        umodel.logp(vars=observed, sum=False),
                                        on_unused_input="ignore"))
        dtypes = {umodel.rvs_to_values[rv].name: umodel.rvs_to_values[rv].type.dtype
                  for rv in umodel.free_RVs}
        _LOG_LIKELIHOOD[model] = (fn, [rv.name for rv in observed],
                                  coords_and_dims_for_inferencedata(umodel),
                                  [rv.name for rv in model.free_RVs], dtypes,
                                  _batched_log_likelihood(umodel, observed))
    return _LOG_LIKELIHOOD[model]


def _batched_log_likelihood(umodel, observed):
    """``(fn, value names)``: the pointwise log likelihood at a batch of draws in one
    call (``vectorize_graph`` over the value variables, as :func:`_predictive_function`
    does for the draws); None where the graph does not vectorise."""
    # local: PyTensor and PyMC only once a fit runs (see compile_model)
    import pytensor.tensor as pt
    from pytensor.graph.replace import vectorize_graph

    from .compile_cache import compile_function

    values = list(umodel.value_vars)
    batches = {v: pt.tensor(f"{v.name}_draws", dtype=v.type.dtype, shape=(None, *v.type.shape))
               for v in values}
    try:
        outputs = vectorize_graph(umodel.logp(vars=observed, sum=False), replace=batches)
    except (ValueError, NotImplementedError, TypeError):
        return None
    fn = compile_function([batches[v] for v in values], outputs, on_unused_input="ignore")
    return fn, [v.name for v in values]


def add_log_likelihood(tree, model):
    """``pm.compute_log_likelihood(tree, model=model)`` with its function compiled once
    per model (PyMC compiles it at every call, ~0.2–0.4 s): the same values, from the
    same public pieces (``remove_value_transforms``, ``compile_fn``,
    ``apply_function_over_dataset``). ``tree`` gains its ``log_likelihood`` group."""
    # local: PyMC only once a fit runs (see compile_model)
    from pymc.backends.arviz import apply_function_over_dataset

    fn, names, (coords, dims), free, dtypes, batched = _log_likelihood_function(model)
    inputs = tree["posterior"].to_dataset()[free].astype(dtypes, copy=False)
    if batched is not None:
        tree["log_likelihood"] = _log_likelihood_in_one_call(batched, inputs, names, coords,
                                                             dims)
        return tree
    tree["log_likelihood"] = apply_function_over_dataset(
        fn, inputs, output_var_names=names, sample_dims=("chain", "draw"), dims=dims,
        coords=coords, progressbar=False)
    return tree


def _log_likelihood_in_one_call(batched, inputs, names, coords, dims):
    """What ``apply_function_over_dataset`` returns for the log likelihood, from one
    call of the batched function: the same values (``tests/inference/test_reuse.py``),
    laid out by the same ``dict_to_dataset``, without its loop over the draws
    (~15 µs a draw; 0.03–0.2 s of a fit's 2000)."""
    # local: PyMC only once a fit runs (see compile_model)
    import pymc
    from pymc.backends.arviz import dict_to_dataset

    fn, value_names = batched
    sample = {d: inputs[d].values for d in ("chain", "draw")}
    shape = tuple(len(v) for v in sample.values())
    n = int(np.prod(shape))
    arrays = [np.asarray(inputs[name].values).reshape(n, *inputs[name].shape[2:])
              for name in value_names]
    out = {name: np.reshape(v, (*shape, *np.shape(v)[1:]))
           for name, v in zip(names, fn(*arrays), strict=True)}
    return dict_to_dataset(out, inference_library=pymc, dims=dims,
                           coords={**coords, **sample}, sample_dims=list(sample),
                           skip_event_dims=True)


_PREDICTIVE = weakref.WeakKeyDictionary()


def _without_size(observed):
    """The observed variables, each with its ``size`` dropped where it is redundant.

    An observation given as ``pm.Data`` of no fixed length gets the size of its data
    (``size = data.shape``, the stick-slip rows'), which a batch of draws does not
    broadcast with (``vectorize_graph`` refuses it). Where the parameters' own
    broadcast shape has as many dimensions and equals that size at the model's
    current data, the size says nothing more: the variable is rebuilt without it, on
    the same generator, drawing the same values in the same order. Variables of
    which another observed variable is a function are left as they are.
    """
    # local: PyTensor only once a fit runs (see compile_model)
    from pytensor.graph.traversal import ancestors
    from pytensor.tensor.random.op import RandomVariable
    from pytensor.tensor.type_other import NoneTypeT

    upstream = {v for rv in observed for v in ancestors(rv.owner.inputs)}
    out = []
    for rv in observed:
        node = rv.owner
        op = node.op
        if not isinstance(op, RandomVariable) or rv in upstream:
            out.append(rv)
            continue
        rng, size, *params = node.inputs
        if isinstance(size.type, NoneTypeT):  # no size: nothing to drop
            out.append(rv)
            continue
        plain = op.make_node(rng, None, *params).outputs[1]
        same = plain.type.ndim == rv.type.ndim and _shape_of(plain) == _shape_of(rv)
        out.append(plain if same else rv)
    return out


def _shape_of(variable):
    """The shape of ``variable`` at the model's current data (its shape graph only:
    no draw is made)."""
    return tuple(int(n) for n in variable.shape.eval())


def _predictive_function(model):
    """``(fn, rngs, names, free)``: the observed variables drawn at many posterior draws
    in one call, compiled once a model; None where the graph does not vectorise (an
    observed variable with a size of its own).

    The model's observed variables with each free variable replaced by a batch of its
    posterior draws (``pytensor.graph.replace.vectorize_graph``): one call of a
    compiled function draws the whole posterior predictive, where
    ``pm.sample_posterior_predictive`` calls one per draw (~1 ms each on the Numba
    backend, most of a reused column fit's time).
    """
    # local: PyTensor and PyMC only once a fit runs (see compile_model)
    import pytensor.tensor as pt
    from pymc.pytensorf import collect_default_updates
    from pytensor.graph.replace import vectorize_graph

    from .compile_cache import compile_function

    if model not in _PREDICTIVE:
        free = list(model.free_RVs)
        batches = {rv: pt.tensor(f"{rv.name}_draws", dtype=rv.type.dtype,
                                 shape=(None, *rv.type.shape)) for rv in free}
        observed = list(model.observed_RVs)
        try:
            outputs = vectorize_graph(_without_size(observed), replace=batches)
        except ValueError:  # a size that does not broadcast with the draws: one per draw
            _PREDICTIVE[model] = None
            return None
        rngs = list(collect_default_updates(inputs=list(batches.values()), outputs=outputs))
        fn = compile_function(list(batches.values()), outputs, on_unused_input="ignore")
        _PREDICTIVE[model] = (fn, rngs, [rv.name for rv in observed], [rv.name for rv in free])
    return _PREDICTIVE[model]


def predictive_in_one_call(model) -> bool:
    """Whether :func:`add_posterior_predictive` draws ``model``'s posterior predictive in
    one call (else through PyMC's loop over the draws, ~1–2.5 ms a draw)."""
    return _predictive_function(model) is not None


def add_posterior_predictive(tree, model, seed):
    """``tree`` with a ``posterior_predictive`` group: each observed variable drawn once
    at every posterior draw, from a function compiled once a model
    (:func:`_predictive_function`), its generators seeded by ``seed``
    (``pymc.pytensorf.reseed_rngs``): the same draws for the same posterior and seed.

    The draws are ``pm.sample_posterior_predictive(tree, model=model, random_seed=seed)``'s,
    bit for bit (the same generators, seeded alike, drawing in the same order;
    ``tests/inference/test_reuse.py``), in ~0.05 s where PyMC's loop over 2000 draws
    takes ~1 s.
    """
    # local: PyMC and xarray only once a fit runs (see compile_model)
    import warnings

    import pymc as pm
    import xarray as xr
    from pymc.pytensorf import reseed_rngs

    function = _predictive_function(model)
    if function is None:  # PyMC's loop over the draws (its function cached by the model)
        with warnings.catch_warnings():
            # The model's Potentials are prior terms (the K·µ reparameterisation) and the
            # steady-row likelihood; predictive draws given posterior draws do not depend
            # on them, so PyMC's warning about them does not apply.
            warnings.filterwarnings("ignore", message="The effect of Potentials")
            return pm.sample_posterior_predictive(tree, model=model, extend_inferencedata=True,
                                                  random_seed=seed, progressbar=False)
    fn, rngs, names, free = function
    posterior = tree["posterior"]
    chains, draws = posterior.sizes["chain"], posterior.sizes["draw"]
    reseed_rngs(rngs, seed)
    values = fn(*[np.asarray(posterior[name].values).reshape(chains * draws,
                                                             *posterior[name].shape[2:])
                  for name in free])
    group = {}
    for name, v in zip(names, values, strict=True):
        v = np.reshape(v, (chains, draws, *np.shape(v)[1:]))
        # ArviZ's layout, as PyMC writes it: chain, draw, then <name>_dim_<i>
        dims = ["chain", "draw", *(f"{name}_dim_{i}" for i in range(v.ndim - 2))]
        group[name] = xr.DataArray(v, dims=dims, coords={d: np.arange(n) for d, n in
                                                          zip(dims, v.shape, strict=True)})
    tree["posterior_predictive"] = xr.Dataset(group)
    return tree
