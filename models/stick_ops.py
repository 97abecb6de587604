"""PyTensor Ops of the stick-slip solvers and their gradients (DESIGN.md §2, eqs. 2–3).

- :func:`stick_time_tensor` (and :func:`slider_stick_time_tensor`): the larger
  root ``t`` of ``g(t) = S(t) − F_min − kVt``, one Op (:class:`StickTimeOp`) for
  both strength laws; its gradient is the implicit-function theorem ``dt/dθ =
  −(∂g/∂θ)/(∂g/∂t)``, evaluated in closed form by the row loop that finds the
  root (:mod:`.stick_loops`) and returned as a Jacobian output;
- :func:`peak_tensor`: ``t_peak``, ``g(t_peak)`` and ``−g″(t_peak)``, from the
  Op's ``t₀``, ``g′(t₀)``, ``g″(t₀)`` (closed-form partial derivatives from the
  loop) and one symbolic Newton step; :func:`peak_gap_tensor`: ``max_t g(t)``,
  whose gradient is the envelope theorem, ``∂g/∂θ`` at the fixed ``t_peak``;
- :func:`continued_stick_time_tensor` and its slider twin: the stick time
  continued through the transition (:func:`.stick.continued_stick_time`). The
  column's, and its :func:`peak_gap_tensor`, are one :class:`FusedRowsOp` each,
  whose loop evaluates the value and its gradient (measured on
  ``data/stickslip.csv``: the model's graph 1073 → 720 nodes before rewriting,
  ``logp, ∇logp`` compiled in 1.2 s of CPU instead of 3.1 s, a gradient in 54 µs
  instead of 142 µs); :func:`continued_stick_time_graph` and
  :func:`peak_gap_graph` compose the same symbolically, the references of the
  tests.

No symbolic second or third derivative of the Janssen strength enters a
graph: those made PyTensor's rewriting of a stick-slip model take 8–9 s of
CPU per compile (measured on the bundled file; now under 1 s for the Ops).

``perform`` runs the row loops of :mod:`.stick_loops` (compiled by Numba
unless :data:`.stick.FAST_SOLVERS` is False). For PyTensor's Numba backend
(nutpie, and PyMC's default linker) the Ops get a nopython implementation that
calls the same compiled loops, registered through PyTensor's dispatch
(:func:`register_numba`).
"""

import hashlib
import math
from pathlib import Path

import numpy as np
import pytensor.tensor as pt
from pytensor.gradient import DisconnectedType, disconnected_grad
from pytensor.graph.basic import Apply
from pytensor.graph.op import Op

from . import stick
from .constants import PAPER, Constants
from .stick import (
    FAR_EXCESS,
    HORIZON_S,
    PEAK_END_FACTOR,
    PEAK_FLOOR_S,
    SATURATE_AT,
    SMOOTH_REL,
    continued_rows,
    margin_rows,
    peak_gap_rows,
    peak_slope_rows,
    slider_peak_curvature,
    stick_gap,
)
from .stick_loops import loops

__all__ = ["StickTimeOp", "PeakTimeOp", "FusedRowsOp", "stick_time_tensor", "peak_gap_tensor",
           "peak_gap_graph", "continued_stick_time_graph",
           "slider_stick_time_tensor", "peak_tensor", "continued_stick_time_tensor",
           "slider_continued_stick_time_tensor", "strength_margin_tensor", "register_numba"]


class _RowsWithJacobianOp(Op):
    """An Op of a row loop whose last output is the Jacobian of its first:
    ``jac[j] = d(output 0)/d(input j)``, computed by the loop in closed form, so
    the gradient is the cotangent of output 0 times those rows (the other
    outputs, a regime or a slope, carry none through here)."""

    @staticmethod
    def _row_outputs(inputs, jac_rows, *, regime):
        """``(inputs as float64 tensors, output types)``: output 0, the int8 regime
        (if ``regime``), and the ``(jac_rows, ...)`` Jacobian."""
        inputs = [pt.as_tensor_variable(a, dtype="float64") for a in inputs]
        ndim = inputs[0].ndim
        types = [pt.TensorType("float64", shape=(None,) * ndim)]
        if regime:
            types.append(pt.TensorType("int8", shape=(None,) * ndim))
        types.append(pt.TensorType("float64", shape=(jac_rows,) + (None,) * ndim))
        return inputs, [t() for t in types]

    def pullback(self, inputs, outputs, cotangents):
        if not isinstance(cotangents[-1].type, DisconnectedType):
            raise NotImplementedError(f"{type(self).__name__}: the Jacobian output has no "
                                      "gradient")
        if isinstance(cotangents[0].type, DisconnectedType):
            return [pt.zeros_like(x) for x in inputs]
        jac = outputs[-1]
        return [cotangents[0] * jac[j] for j in range(len(inputs))]


class StickTimeOp(_RowsWithJacobianOp):
    """Larger root of ``g(t)`` per row, the regime (:class:`.stick.Regime`) and
    ``dt/dθ``, for the strength law ``law`` (``"column"`` or ``"slider"``).

    Inputs ``(V, F_min, H, K·µs0, K·βs, k)`` for the Janssen column and ``(V,
    F_min, F_N, µs0, βs, k)`` for a slider on a spring. Outputs ``(t, regime,
    jac)``: ``jac[j] = dt/d(input j)``, the implicit-function theorem ``−(∂g/∂θ)/
    (∂g/∂t)`` evaluated by the row loop in closed form (0 on rows without a slip),
    which is the whole gradient: the graph holds no symbolic copy of ``g``. A
    proposal outside the model (an aging rate below 0, a non-finite value) is a
    row that never slips, not an error, and leaves the other rows alone.
    """

    __props__ = ("constants", "law")

    def __init__(self, constants, law="column"):
        self.constants = constants
        self.law = law

    def make_node(self, *inputs):
        return Apply(self, *self._row_outputs(inputs, 6, regime=True))

    def perform(self, node, inputs, outputs):
        c = self.constants
        shape = np.broadcast_shapes(*(np.shape(a) for a in inputs))
        flat = [np.ascontiguousarray(np.broadcast_to(a, shape), dtype=float).reshape(-1)
                for a in inputs]
        rows = loops(compiled=stick.FAST_SOLVERS).stick if self.law == "column" else \
            loops(compiled=stick.FAST_SOLVERS).slider
        t, regime, jac = rows(*flat, c.radius_m, c.weight_per_height_N_m, HORIZON_S,
                              stick.MAX_ITER, stick.RTOL)
        outputs[0][0] = t.reshape(shape)
        outputs[1][0] = regime.reshape(shape)
        outputs[2][0] = jac.reshape((6, *shape))

    def infer_shape(self, node, shapes):
        return [shapes[0], shapes[0], (6, *shapes[0])]

    def connection_pattern(self, node):
        return [[True, False, True] for _ in node.inputs]


class PeakTimeOp(Op):
    """Time ``t₀`` of the maximum of the column law's ``g``, and ``g′(t₀)``, ``g″(t₀)``.

    Outputs ``(t₀, g′, g″, g‴, jac)``. ``t₀`` is used only under ``disconnected_grad``
    (its gradient is zero here: nutpie's rewrites strip ``disconnected_grad``), and
    so is ``g‴``; ``g′`` and ``g″`` carry the partial derivatives at the fixed ``t₀``
    that the loop computes in closed form (``jac``, :func:`.stick.peak_slope_rows`), so the
    graph holds no symbolic second or third derivative of the Janssen strength
    (those took ~8 s of PyTensor rewriting per compiled model, measured).
    """

    __props__ = ("constants",)

    def __init__(self, constants):
        self.constants = constants

    def make_node(self, *inputs):
        inputs = [pt.as_tensor_variable(a, dtype="float64") for a in inputs]
        ndim = inputs[0].ndim
        out = pt.TensorType("float64", shape=(None,) * ndim)
        jac = pt.TensorType("float64", shape=(2, 5) + (None,) * ndim)
        return Apply(self, inputs, [out(), out(), out(), out(), jac()])

    def perform(self, node, inputs, outputs):
        v, _, h, p0, q = np.broadcast_arrays(*inputs)
        for storage, value in zip(outputs, peak_slope_rows(v, h, p0, q, self.constants),
                                  strict=True):
            storage[0] = value

    def infer_shape(self, node, shapes):
        return [shapes[0]] * 4 + [(2, 5, *shapes[0])]

    def pullback(self, inputs, outputs, cotangents):
        # ∂g′/∂θ and ∂g″/∂θ at the fixed t₀ (jac); t₀ itself contributes nothing
        # (envelope theorem, see peak_gap_tensor); jac is not differentiable.
        jac = outputs[4]
        if not isinstance(cotangents[4].type, DisconnectedType):
            raise NotImplementedError("PeakTimeOp: the slopes' Jacobian has no gradient")
        grads = [pt.zeros_like(x) for x in inputs]
        for k in (1, 2):
            if not isinstance(cotangents[k].type, DisconnectedType):
                grads = [g + cotangents[k] * jac[k - 1, i] for i, g in enumerate(grads)]
        return grads


class FusedRowsOp(_RowsWithJacobianOp):
    """One output per row of the column law and its Jacobian, from one fused row loop.

    ``kind`` is ``"continued"``: the stick time continued through the transition
    (:func:`.stick.continued_rows`; outputs ``(t, regime, jac)``), or ``"peak_gap"``:
    ``max_t g(t)`` with the envelope theorem's gradient (:func:`.stick.peak_gap_rows`;
    outputs ``(G, jac)``), or ``"margin"``: the strength scatter's threshold of sticking
    ``ε_min`` with the envelope theorem's gradient (:func:`.stick.margin_rows`; outputs
    ``(ε_min, jac)``). Inputs ``(V, F_min, H, K·µs0, K·βs)``; ``jac[j]`` is the
    derivative of the first output in input ``j``, computed by the loop in closed
    form, so the graph holds neither ``g`` nor the continuation symbolically (they
    were ~900 of a stick-slip model's ~1070 nodes before rewriting, and most of its
    compile time).
    """

    __props__ = ("constants", "kind")

    def __init__(self, constants, kind):
        self.constants = constants
        self.kind = kind

    def make_node(self, *inputs):
        return Apply(self, *self._row_outputs(inputs, 5, regime=self.kind == "continued"))

    def perform(self, node, inputs, outputs):
        rows = {"continued": continued_rows, "peak_gap": peak_gap_rows,
                "margin": margin_rows}[self.kind]
        for storage, value in zip(outputs, rows(*inputs, self.constants), strict=True):
            storage[0] = value

    def infer_shape(self, node, shapes):
        jac = (5, *shapes[0])
        return [shapes[0], shapes[0], jac] if self.kind == "continued" else [shapes[0], jac]

    def connection_pattern(self, node):
        if self.kind == "continued":
            return [[True, False, True] for _ in node.inputs]
        return [[True, True] for _ in node.inputs]


_OP_CACHE: dict = {}


def _op(op_class, constants, *law):
    key = (op_class, constants, *law)
    if key not in _OP_CACHE:
        _OP_CACHE[key] = op_class(constants, *law)
    return _OP_CACHE[key]


def _tensor_inputs(*arrays):
    return pt.broadcast_arrays(*(pt.as_tensor_variable(a, dtype="float64") for a in arrays))


def stick_time_tensor(*, velocity_um_s, force_min_N, height_m, p_s0, q_s,
                      constants: Constants = PAPER):
    """Stick time as a differentiable PyTensor expression.

    Same arguments as :func:`.stick.solve_stick_time` (tensors or arrays).
    Returns ``(t_stick_s, regime)``: rows without a slip have ``t_stick_s =
    0`` (so ``F_max = F_min``, the zero-amplitude limit) and zero gradient;
    the regime output carries no gradient. The gradient of ``t_stick_s`` is
    the implicit-function-theorem one.
    """
    inputs = _tensor_inputs(velocity_um_s, force_min_N, height_m, p_s0, q_s,
                            constants.stiffness_N_m)
    t, regime, _ = _op(StickTimeOp, constants)(*inputs)
    return t, regime


def slider_stick_time_tensor(*, velocity_um_s, force_min_N, stiffness_N_m, normal_load_N,
                             mu_s0, beta_s):
    """Stick time of a slider on a spring as a differentiable PyTensor expression.

    Same arguments as :func:`.stick.solve_slider_stick_time`; same outputs and
    gradient as :func:`stick_time_tensor` (the same Op, with the slider's law).
    """
    inputs = _tensor_inputs(velocity_um_s, force_min_N, normal_load_N, mu_s0, beta_s,
                            stiffness_N_m)
    t, regime, _ = _op(StickTimeOp, PAPER, "slider")(*inputs)
    return t, regime


def peak_gap_tensor(*, velocity_um_s, force_min_N, height_m, p_s0, q_s,
                    constants: Constants = PAPER):
    """``max_t g(t)`` as a differentiable PyTensor expression [N].

    The gradient follows the envelope theorem: at the maximum ``∂g/∂t = 0``,
    so ``d max g/dθ = ∂g/∂θ`` evaluated at the fixed ``t_peak``. One Op
    (:class:`FusedRowsOp`, :func:`.stick.peak_gap_rows`) finds ``t_peak`` and
    evaluates ``g`` and ``∂g/∂θ`` there; :func:`peak_gap_graph` is the same
    quantity composed from :class:`PeakTimeOp` and the symbolic :func:`.stick.stick_gap`.
    """
    inputs = _tensor_inputs(velocity_um_s, force_min_N, height_m, p_s0, q_s)
    return _op(FusedRowsOp, constants, "peak_gap")(*inputs)[0]


def strength_margin_tensor(*, velocity_um_s, force_min_N, height_m, p_s0, q_s,
                           constants: Constants = PAPER):
    """``ε_min = min_t [log(F_min + kVt) − log S(t)]`` as a differentiable PyTensor
    expression [-]: a row whose strength scatter ``ε`` is below it slides steadily
    (:func:`.stick.margin_rows`). One Op (:class:`FusedRowsOp`); its gradient is the
    envelope theorem's, ``∂/∂θ`` at the fixed minimiser."""
    inputs = _tensor_inputs(velocity_um_s, force_min_N, height_m, p_s0, q_s)
    return _op(FusedRowsOp, constants, "margin")(*inputs)[0]


def peak_gap_graph(*, velocity_um_s, force_min_N, height_m, p_s0, q_s,
                   constants: Constants = PAPER):
    """:func:`peak_gap_tensor` composed symbolically: ``t_peak`` from :class:`PeakTimeOp`
    held fixed, ``g`` from :func:`.stick.stick_gap` (a reference for the fused Op)."""
    inputs = _tensor_inputs(velocity_um_s, force_min_N, height_m, p_s0, q_s)
    t_peak = disconnected_grad(_op(PeakTimeOp, constants)(*inputs)[0])
    v, fmin, h, p0, q = inputs
    return stick_gap(t_peak, velocity_um_s=v, force_min_N=fmin, height_m=h, p_s0=p0,
                     q_s=q, constants=constants)


def peak_tensor(*, velocity_um_s, force_min_N, height_m, p_s0, q_s,
                constants: Constants = PAPER):
    """``t_peak``, ``G = g(t_peak)`` and ``c = −g″(t_peak)`` of the column law, differentiable.

    ``t_peak`` is the Op's root of ``g′(t) = 0`` held fixed, then corrected by one
    symbolic Newton step ``t₁ = t₀ − g′(t₀)/g″(t₀)``: the value is unchanged (``g′(t₀)
    ≈ 0``) and its gradient is the implicit-function one, ``dt_peak/dθ = −(∂g′/∂θ)/g″``.
    Where the maximum is held at an end of the search interval there is no correction.
    Returns tensors ``(t_peak_s, gap_N, curvature_N_s2)``.
    """
    inputs = _tensor_inputs(velocity_um_s, force_min_N, height_m, p_s0, q_s)
    v, fmin, h, p0, q = inputs
    t0, d1, d2, d3, _ = _op(PeakTimeOp, constants)(*inputs)
    t0, d3 = disconnected_grad(t0), disconnected_grad(d3)
    interior = ((t0 > PEAK_END_FACTOR * PEAK_FLOOR_S) & (t0 < HORIZON_S / PEAK_END_FACTOR)
                & (d2 < 0))
    t_peak = t0 - pt.switch(interior, d1 / pt.switch(interior, d2, -1.0), 0.0)
    gap = stick_gap(t_peak, velocity_um_s=v, force_min_N=fmin, height_m=h, p_s0=p0, q_s=q,
                    constants=constants)
    # g″ at t_peak to first order, g″(t₀) + g‴(t₀)(t_peak − t₀): its gradient is the
    # total derivative ∂g″/∂θ + g‴ dt_peak/dθ, the peak moving with θ.
    return t_peak, gap, pt.maximum(-(d2 + d3 * (t_peak - t0)), 0.0)


def continued_stick_time_tensor(*, velocity_um_s, force_min_N, height_m, p_s0, q_s,
                                constants: Constants = PAPER):
    """Stick time of the column law continued through the transition (differentiable).

    :func:`.stick.continued_stick_time` of the root, ``t_peak``, ``G`` and ``c``,
    continuous and C¹ in the parameters where a row's root appears or vanishes. Rows
    that never slip (``α ≥ 1``, beyond the horizon) keep ``t = 0``. One Op
    (:class:`FusedRowsOp`, :func:`.stick.continued_rows`) evaluates it and its
    gradient; :func:`continued_stick_time_graph` composes the same from
    :func:`stick_time_tensor` and :func:`peak_tensor`. Returns ``(t_s, regime)``.
    """
    inputs = _tensor_inputs(velocity_um_s, force_min_N, height_m, p_s0, q_s)
    t, regime, _ = _op(FusedRowsOp, constants, "continued")(*inputs)
    return t, regime


def continued_stick_time_graph(*, velocity_um_s, force_min_N, height_m, p_s0, q_s,
                               constants: Constants = PAPER):
    """:func:`continued_stick_time_tensor` composed symbolically from the root's Op
    (:func:`stick_time_tensor`), :func:`peak_tensor` and :func:`.stick.continued_stick_time`
    (the reference the fused Op is tested against; ~900 graph nodes with its gradient)."""
    kw = dict(velocity_um_s=velocity_um_s, force_min_N=force_min_N, height_m=height_m,
              p_s0=p_s0, q_s=q_s, constants=constants)
    t_root, regime = stick_time_tensor(**kw)
    t_peak, gap, curvature = peak_tensor(**kw)
    return _continued(t_root, regime, t_peak, gap, curvature), regime


def slider_continued_stick_time_tensor(*, velocity_um_s, force_min_N, stiffness_N_m,
                                       normal_load_N, mu_s0, beta_s):
    """Stick time of a slider continued through the transition (differentiable).

    As :func:`continued_stick_time_tensor`, with the slider's closed-form ``t_peak``
    and ``g″(t_peak)`` (:func:`.stick.slider_peak_gap`). Returns ``(t_s, regime)``.
    """
    kw = dict(velocity_um_s=velocity_um_s, force_min_N=force_min_N,
              stiffness_N_m=stiffness_N_m, normal_load_N=normal_load_N, mu_s0=mu_s0,
              beta_s=beta_s)
    t_root, regime = slider_stick_time_tensor(**kw)
    v, fmin, k, fn, mu0, beta = _tensor_inputs(*kw.values())
    t_peak, gap = stick.slider_peak_gap(velocity_um_s=v, force_min_N=fmin, stiffness_N_m=k,
                                  normal_load_N=fn, mu_s0=mu0, beta_s=beta)
    curvature = slider_peak_curvature(t_peak_s=t_peak, normal_load_N=fn, beta_s=beta)
    return _continued(t_root, regime, t_peak, gap, curvature), regime


def _continued(t_root, regime, t_peak, gap, curvature):
    return stick.continued_by_regime(t_root_s=t_root, regime=regime, t_peak_s=t_peak,
                                     gap_N=gap, curvature_N_s2=curvature)


# ---------------------------------------------------------------------------
# PyTensor's Numba backend
# ---------------------------------------------------------------------------


def source_version() -> int:
    """Hash of the solver's source files: the salt of PyTensor's on-disk Numba cache
    key, so that an edit of the loops or guards never reuses stale compiled code."""
    here = Path(__file__).resolve().parent
    files = ("stick.py", "stick_loops.py", "stick_ops.py", "special.py", "friction.py")
    digest = hashlib.sha256(b"".join((here / f).read_bytes() for f in files))
    return int(digest.hexdigest()[:12], 16)


def register_numba() -> bool:
    """Give PyTensor's Numba backend a nopython implementation of both Ops.

    Without it the backend runs ``perform`` in object mode, which costs
    seconds of compilation per process and a Python call per evaluation.
    The implementation calls the same compiled loops as ``perform``.
    Returns whether the Ops were registered.
    """
    if not stick.FAST_SOLVERS:
        return False
    try:
        # local, inside try: the Numba backend is optional in PyTensor, and importing it
        # imports Numba (+0.4–0.6 s), paid only when the Ops are registered
        from pytensor.link.numba.dispatch.basic import (
            numba_njit,
            register_funcify_default_op_cache_key,
        )
    except ImportError:  # a PyTensor without the Numba backend
        return False
    compiled = loops()
    if not hasattr(compiled.stick, "py_func"):  # Numba failed: the loops are interpreted
        return False
    stick_loop, peak_loop, slider_loop = compiled.stick, compiled.peak, compiled.slider

    @register_funcify_default_op_cache_key(StickTimeOp)
    def _funcify_stick(op, node=None, **kwargs):
        rows = stick_loop if op.law == "column" else slider_loop
        radius, weight = op.constants.radius_m, op.constants.weight_per_height_N_m
        max_iter, rtol = stick.MAX_ITER, stick.RTOL

        @numba_njit
        def stick_time(v, fmin, a, b, c, k):
            shape = v.shape
            t, regime, jac = rows(v.ravel().copy(), fmin.ravel().copy(), a.ravel().copy(),
                                  b.ravel().copy(), c.ravel().copy(), k.ravel().copy(),
                                  radius, weight, HORIZON_S, max_iter, rtol)
            return t.reshape(shape), regime.reshape(shape), jac.reshape((6,) + shape)

        return stick_time, source_version()

    @register_funcify_default_op_cache_key(PeakTimeOp)
    def _funcify_peak(op, node=None, **kwargs):
        c = op.constants
        radius, weight, stiffness = c.radius_m, c.weight_per_height_N_m, c.stiffness_N_m
        u_floor, u_horizon = math.log(stick.PEAK_FLOOR_S), math.log(HORIZON_S)
        max_iter, utol = stick.PEAK_MAX_ITER, stick.PEAK_UTOL

        @numba_njit
        def peak_time(v, fmin, h, p0, q):
            shape = v.shape
            t, d1, d2, d3, jac = peak_loop(v.ravel().copy(), h.ravel().copy(),
                                           p0.ravel().copy(), q.ravel().copy(), radius,
                                           stiffness, weight, u_floor, u_horizon, max_iter,
                                           utol)
            return (t.reshape(shape), d1.reshape(shape), d2.reshape(shape), d3.reshape(shape),
                    jac.reshape((2, 5) + shape))

        return peak_time, source_version()

    continued_loop, peak_gap_loop = compiled.continued, compiled.peak_gap
    margin_loop = compiled.margin

    @register_funcify_default_op_cache_key(FusedRowsOp)
    def _funcify_fused(op, node=None, **kwargs):
        c = op.constants
        radius, weight, stiffness = c.radius_m, c.weight_per_height_N_m, c.stiffness_N_m
        u_floor, u_horizon = math.log(stick.PEAK_FLOOR_S), math.log(HORIZON_S)
        max_iter, rtol = stick.MAX_ITER, stick.RTOL
        peak_iter, utol = stick.PEAK_MAX_ITER, stick.PEAK_UTOL

        if op.kind == "continued":
            @numba_njit
            def fused(v, fmin, h, p0, q):
                shape = v.shape
                t, regime, jac = continued_loop(
                    v.ravel().copy(), fmin.ravel().copy(), h.ravel().copy(),
                    p0.ravel().copy(), q.ravel().copy(), radius, stiffness, weight, HORIZON_S,
                    max_iter, rtol, u_floor, u_horizon, peak_iter, utol, PEAK_END_FACTOR,
                    SMOOTH_REL, SATURATE_AT, FAR_EXCESS)
                return t.reshape(shape), regime.reshape(shape), jac.reshape((5,) + shape)
        elif op.kind == "margin":
            @numba_njit
            def fused(v, fmin, h, p0, q):
                shape = v.shape
                eps_min, jac = margin_loop(v.ravel().copy(), fmin.ravel().copy(),
                                           h.ravel().copy(), p0.ravel().copy(),
                                           q.ravel().copy(), radius, stiffness, weight,
                                           u_floor, u_horizon, peak_iter, utol)
                return eps_min.reshape(shape), jac.reshape((5,) + shape)
        else:
            @numba_njit
            def fused(v, fmin, h, p0, q):
                shape = v.shape
                gap, jac = peak_gap_loop(v.ravel().copy(), fmin.ravel().copy(),
                                         h.ravel().copy(), p0.ravel().copy(), q.ravel().copy(),
                                         radius, stiffness, weight, u_floor, u_horizon,
                                         peak_iter, utol)
                return gap.reshape(shape), jac.reshape((5,) + shape)

        return fused, source_version()

    return True


register_numba()
