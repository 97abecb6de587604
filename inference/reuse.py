"""Compile once, fit many: one compiled model per model structure, the observations swapped in.

Simulation-based calibration, the benchmark and the tests fit many datasets
that share one design: the same rows, covariates and priors, other observed
values. :func:`janssen.models.scenes.build_model` builds a fresh PyMC model
for each, and compiling its ``logp, ∇logp`` costs far more than sampling it
(measured on a loaded two-core machine, column scene: ~0.7 s of graph
rewriting and ~1.7 s of Numba compilation a fit, against ~0.5 s of
sampling; the Numba cache cannot help, because the observed values are
constants of the graph and so enter its key).

:func:`compiled_spec` keeps, per thread, a few *compiled models*. The first
model of a structure becomes the template: each observed variable's data (a
constant of its graph) is replaced by a PyTensor shared variable of the same
type in ``model.rvs_to_values``, and ``logp, ∇logp`` is compiled once. A
later model of the same structure is not compiled: the template's shared
variables take its observed values, and the spec returned is the new one
(its data, start values and reports) with the template's model.

"Same structure" is checked, never assumed: the new model's log density
and its reported outputs (free variables and deterministics, in terms of
the value variables) must be the same computation as the template's
(:func:`pytensor.graph.basic.equal_computations`) once each model's observed
values and its ``pm.Data`` variables (of the same names and types) are
identified with the other's; those are swapped in. The data are values computed
from the observations (the stick-slip rows' inverted ``K·µs``) and the outcomes
a design does not fix: which rows stick, as index arrays of no fixed length
(:func:`janssen.models.scene_stickslip.column_stickslip`), so that the lengths of
the observations may differ too. The rows' covariates, the condition offsets
log10(V/V_ref) and RH − RH_ref and a column's heights, directions and stated
scatter, are data as well (:meth:`janssen.models.model_builder.Builder.covariate`):
other velocities, humidities or heights, or another V_ref, are the same compiled
model. Any difference in a prior hyperparameter or a fixed value compiles a
model of its own, and so does one in
the parameters held (a dataset whose rows all stick, or none). Models holding
shared settings of their own (``spec.shared``: the gap's K(V) anchor) are
never reused here (:mod:`.gap.compiled` handles those).

A reused compiled model gives exactly the fresh build's result for the same
data and seed (``tests/test_reuse.py``): the same graph, the same values.
"""

import contextlib
import dataclasses
import threading
from dataclasses import dataclass, field

import numpy as np

__all__ = ["CompiledModel", "compile_model", "same_structure", "compiled_spec", "MAX_MODELS",
           "clear", "across_fits", "in_fits", "observations_as_shared"]

#: Compiled models kept per thread (least recently used dropped first). Before the
#: column's sticking rows were data, a stick-slip SBC of 100 simulations drew 14
#: distinct models (seed 0), 25 compiles with 8 kept, 14 with 16.
MAX_MODELS = 16

_LOCAL = threading.local()
#: Whether :func:`janssen.inference.fitting.fit` reuses compiled models (:func:`across_fits`).
_IN_FITS = [False]


@dataclass
class CompiledModel:
    """A template model with shared observations and its compiled ``logp, ∇logp``.

    Attributes
    ----------
    spec : ModelSpec
        The spec the template was built from (its ``model`` holds the shared
        observations).
    fn : ValueGradFunction
        Compiled ``x ↦ (logp, ∇logp)`` (:func:`.unconstrained.logp_dlogp`).
    observed : dict
        Observed variable name → its shared variable.
    signature : tuple
        ``(outputs, observed constants, inputs)`` of the template as built
        (before the swap), for :func:`same_structure`.
    fits : int
        Specs served (the first included).
    """

    spec: object
    fn: object
    observed: dict
    signature: tuple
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


def same_structure(cm: CompiledModel, spec, names=None) -> bool:
    """Whether ``spec``'s model is ``cm``'s template up to the observed values.

    ``names`` is ``_names(spec)`` when the caller has it: it costs ~25 ms (PyMC's
    ``unobserved_value_vars``), and :func:`compiled_spec` compares one spec with up to
    :data:`MAX_MODELS` templates (cProfile, 30 stick-slip SBC simulations: 6 s of 80
    went to recomputing it for each template)."""
    # local: PyTensor (and PyMC, through .unconstrained) only once a fit compiles;
    # fitting imports this module at its top and janssen check imports fitting
    from pytensor.graph.basic import equal_computations

    if spec.shared or (_names(spec) if names is None else names) != cm.names:
        return False
    outputs, observed, inputs = _signature(spec.model)
    ref_outputs, ref_observed, ref_inputs = cm.signature
    # The observed values' lengths may differ (the template's are of no fixed length):
    # where a length is part of the model it is in the graph that is compared
    if len(outputs) != len(ref_outputs) or len(inputs) != len(ref_inputs) or any(
            (a.type.dtype, a.type.ndim) != (b.type.dtype, b.type.ndim)
            for a, b in zip(observed, ref_observed, strict=True)):
        return False
    return equal_computations(outputs, ref_outputs, in_xs=inputs, in_ys=ref_inputs)


def observations_as_shared(model, *, any_length=False) -> dict:
    """Replace each observed variable's data by a shared variable; ``{obs name: shared}``.

    ``model.rvs_to_values`` maps an observed variable to its data, a
    ``TensorConstant`` of the graph; a shared variable of the same dtype and value in
    its place gives the same log density (the same values enter the same operations)
    and lets a caller change the data without a new graph. Its static shape is the
    constant's, or of no fixed length with ``any_length`` (:func:`compile_model`: the
    rows of a branch may differ in number). Observations given as ``pm.Data`` are
    shared already: left as they are, and not in the result (they are the model's
    data variables).
    """
    # local: PyTensor only once a fit compiles (see same_structure)
    import pytensor
    from pytensor.compile.sharedvalue import SharedVariable

    observed = {}
    for rv in model.observed_RVs:
        value = model.rvs_to_values[rv]
        if isinstance(value, SharedVariable):
            continue
        shape = (None,) * value.type.ndim if any_length else value.type.shape
        shared = pytensor.shared(np.array(value.data), name=f"{rv.name}_observed",
                                 shape=shape)
        model.rvs_to_values[rv] = shared
        observed[rv.name] = shared
    return observed


def compile_model(spec, names=None) -> CompiledModel:
    """Make ``spec``'s model a template: shared observations, ``logp, ∇logp`` compiled.

    The spec's model is changed in place (its observed data become shared
    variables holding the same values), so it fits exactly as before. ``names``
    is ``_names(spec)`` when the caller has computed it.
    """
    # local: PyTensor (and PyMC, through .unconstrained) only once a fit compiles;
    # fitting imports this module at its top and janssen check imports fitting
    from .unconstrained import logp_dlogp

    model = spec.model
    signature = _signature(model)
    observed = observations_as_shared(model, any_length=True)
    return CompiledModel(spec=spec, fn=logp_dlogp(model), observed=observed,
                         signature=signature, names=_names(spec) if names is None else names)


def _use(cm: CompiledModel, spec):
    """``spec`` fitted through ``cm``: its observations in the template's shared variables."""
    model, template = spec.model, cm.spec.model
    for rv in model.observed_RVs:
        if rv.name in cm.observed:  # a constant of the graph (pm.Data: swapped in below)
            cm.observed[rv.name].set_value(np.array(model.rvs_to_values[rv].data))
    # pm.Data: values derived from the data, the rows of a branch, observations as data
    for data in model.data_vars:
        template[data.name].set_value(np.array(data.get_value()))
    # Start values not given by the spec's initvals come from the model's own (data-driven).
    for rv in model.free_RVs:
        template.rvs_to_initial_values[template[rv.name]] = model.rvs_to_initial_values.get(rv)
    cm.fits += 1
    return dataclasses.replace(spec, model=cm.spec.model)


def _cache() -> list:
    if not hasattr(_LOCAL, "models"):
        _LOCAL.models = []
    return _LOCAL.models


def compiled_spec(spec):
    """``(spec, fn)`` to fit: a compiled template reused where the structure allows.

    Parameters
    ----------
    spec : ModelSpec
        A freshly built spec (:func:`janssen.models.scenes.build_model`).

    Returns
    -------
    spec : ModelSpec
        ``spec`` itself (now a template) or ``spec`` with the model of a
        template of the same structure, holding ``spec``'s observations.
    fn : ValueGradFunction
        The compiled ``logp, ∇logp`` of that model (``fn=`` of the NUTS and
        Laplace engines).

    Notes
    -----
    The template's shared observations hold the last spec served: fit one
    spec before asking for the next (within a thread).
    """
    models = _cache()
    names = _names(spec) if models and not spec.shared else None
    for i, cm in enumerate(models):
        if same_structure(cm, spec, names):
            models.append(models.pop(i))  # most recently used last
            return _use(cm, spec), cm.fn
    if spec.shared:  # settings of its own: compiled for this spec, not kept
        # local: PyMC and PyTensor (.unconstrained) only once a fit compiles
        from .unconstrained import logp_dlogp

        return spec, logp_dlogp(spec.model)
    cm = compile_model(spec, names)
    cm.fits = 1
    models.append(cm)
    del models[:-MAX_MODELS]
    return spec, cm.fn


def clear():
    """Forget this thread's compiled models."""
    _cache().clear()


@contextlib.contextmanager
def across_fits():
    """Within the block, :func:`janssen.inference.fitting.fit` reuses compiled models.

    Off by default: a reused model holds the observations of the *last* fit, so a
    caller that keeps a :class:`~.fitting.FitResult` and evaluates its
    ``spec.model`` after a later fit of the same structure would see the later
    data. The tests (``tests/conftest.py``) turn it on: they read the trees
    and summaries a fit returns, and fit the same designs many times.
    """
    before = _IN_FITS[0]
    _IN_FITS[0] = True
    try:
        yield
    finally:
        _IN_FITS[0] = before


def in_fits() -> bool:
    """Whether :func:`across_fits` is active."""
    return _IN_FITS[0]
