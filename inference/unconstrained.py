"""The unconstrained space of a PyMC model: one raveled vector, its log density and gradient.

Engines (:mod:`.engines`), the stability report (:mod:`.stability`) and
moment-matched LOO (:mod:`.gap.loo`) all work on the model's value variables
(the free variables after their transforms: log for positive ones, logodds
for bounded ones) raveled into one vector ``x`` in ``model.value_vars``
order. This module is the one implementation of that layout, of the
compiled ``x ↦ (logp, ∇logp)``, and of the constrained → unconstrained
transforms of posterior draws.
"""

import weakref

import numpy as np
import pytensor
import pytensor.tensor as pt
from pymc.pytensorf import join_nonshared_inputs, rewrite_pregrad

from .compile_cache import compile_derived, compile_function

__all__ = ["value_layout", "ravel_point", "unravel_point", "ravel_draws", "raveled_labels",
           "raveled_columns", "logp_dlogp", "logp_dlogp_graph", "raveled_function",
           "forward_transforms", "to_unconstrained"]

_LAYOUTS = weakref.WeakKeyDictionary()


def value_layout(model):
    """``[(name, shape, size)]`` of the value variables, in ``model.value_vars`` order."""
    if model not in _LAYOUTS:  # each initial point costs a (small) compile: once per model
        point = model.initial_point()
        _LAYOUTS[model] = [(v.name, np.shape(point[v.name]), int(np.size(point[v.name])))
                           for v in model.value_vars]
    return _LAYOUTS[model]


def ravel_point(point, layout):
    """``{value var: array}`` → the raveled vector ``x`` of :func:`value_layout`."""
    return np.concatenate([np.ravel(np.asarray(point[name], float)) for name, _, _ in layout])


def unravel_point(x, layout):
    """The raveled vector ``x`` → ``{value var: array}`` (inverse of :func:`ravel_point`)."""
    out, i = {}, 0
    for name, shape, size in layout:
        out[name] = np.reshape(x[i:i + size], shape)
        i += size
    return out


def ravel_draws(draws, layout, batch_shape):
    """``{value var: array (*batch_shape, *shape)}`` → ``(*batch_shape, d)``, the draws
    raveled as :func:`ravel_point` ravels one point (a pooled parameter's vector over its
    runs takes ``size`` columns)."""
    return np.concatenate([np.asarray(draws[name], float).reshape(*batch_shape, size)
                           for name, _, size in layout], axis=-1)


def raveled_labels(layout):
    """One label per entry of the raveled vector: ``name``, or ``name[i]`` in a vector."""
    return [name if shape == () else f"{name}[{i}]"
            for name, shape, size in layout for i in range(size)]


def raveled_columns(model, q):
    """``{value var: its columns of q}``, ``q`` a symbolic (n, d) matrix of raveled points:
    the replacements that batch a model's graph over n points (``vectorize_graph``)."""
    out, i = {}, 0
    for var, (_, shape, size) in zip(model.value_vars, value_layout(model), strict=True):
        out[var] = q[:, i] if shape == () else q[:, i:i + size].reshape((q.shape[0], *shape))
        i += size
    return out


def logp_dlogp_graph(model, logp=None):
    """``(x, [logp, ∇logp])``: the graph of :func:`logp_dlogp`, not compiled.

    The one PyMC's ``Model.logp_dlogp_function(ravel_inputs=True)`` compiles (its
    ``ValueGradFunction``), built from the same public parts: the log density
    simplified before its gradient is taken (``pymc.pytensorf.rewrite_pregrad``),
    ``pytensor.grad`` in every value variable, the gradients joined, and the value
    variables replaced by slices of one raveled vector ``x``. Its own function object
    is what callers need: a PyTensor ``Function``, whose input checks can be turned
    off (``trust_input``) and which the on-disk cache (:mod:`.compile_cache`) stores.
    ``logp``: ``model.logp()`` if already built.
    """
    cost = rewrite_pregrad(model.logp() if logp is None else logp)
    grads = pytensor.grad(cost, model.value_vars, disconnected_inputs="ignore")
    for grad, var in zip(grads, model.value_vars, strict=True):
        grad.name = f"{var.name}_grad"
    joined = pt.join(0, *[pt.as_tensor(g).ravel() for g in grads])
    outputs, x = join_nonshared_inputs(point=model.initial_point(), inputs=model.value_vars,
                                       outputs=[cost, joined], make_inputs_shared=False)
    return x, outputs


def logp_dlogp(model):
    """Compiled ``x ↦ [logp, ∇logp]`` on the raveled unconstrained vector (a PyTensor
    ``Function``; :func:`logp_dlogp_graph`), through the on-disk cache of compiled
    functions when it is on (:mod:`.compile_cache`).

    Input checks stay on here; :func:`janssen.inference.engines.run_engine` turns them
    off (``trust_input``) where every input is a contiguous float64 vector of the layout.
    """
    # Keyed by the log density's graph (compile_derived): a cached model skips the
    # gradient's construction, 0.5-1 s of CPU a process. The raveling reads the layout.
    logp = model.logp()

    def build():
        x, outputs = logp_dlogp_graph(model, logp)
        return [x], outputs

    return compile_derived(list(model.value_vars), [logp], build,
                           purpose=f"logp_dlogp ravel_inputs layout={value_layout(model)!r}")


def raveled_function(model, outputs):
    """Compile ``x ↦ outputs`` with ``x`` the raveled value variables (through the
    on-disk cache, :func:`.compile_cache.compile_function`)."""
    outs, x = join_nonshared_inputs(model.initial_point(), outputs, model.value_vars)
    return compile_function([x], outs, on_unused_input="ignore")


def forward_transforms(model, *, batch_ndim=0):
    """``{rv name: (value var name, compiled forward transform or None)}``.

    Parameters
    ----------
    model : pymc.Model
    batch_ndim : int
        Leading dimensions of the draws the transforms are applied to (2 for
        ``(chain, draw)`` arrays, 0 for one point); the transforms are
        elementwise in them.
    """
    out = {}
    for rv in model.free_RVs:
        value = model.rvs_to_values[rv]
        transform = model.rvs_to_transforms.get(rv)
        if transform is None:
            out[rv.name] = (value.name, None)
            continue
        x = pt.tensor(dtype="float64", shape=(None,) * batch_ndim + rv.type.shape)
        y = transform.forward(x, *rv.owner.inputs)
        out[rv.name] = (value.name, pytensor.function([x], y, on_unused_input="ignore"))
    return out


def to_unconstrained(forward, values):
    """Constrained ``{rv: value}`` → unconstrained ``{value var: value}`` by ``forward``."""
    return {vname: (np.asarray(values[rv], float) if fn is None else fn(values[rv]))
            for rv, (vname, fn) in forward.items()}
