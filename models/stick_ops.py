"""PyTensor Ops of the stick-slip solvers and their gradients (DESIGN.md §2, eqs. 2–3).

- :func:`stick_time_tensor`: the larger root ``t`` of ``g(t) = S(t) − F_min −
  kVt``; its gradient is the implicit-function theorem ``dt/dθ =
  −(∂g/∂θ)/(∂g/∂t)``, built from the symbolic :func:`.stick.stick_gap` (one
  implementation of the physics);
- :func:`peak_gap_tensor`: ``max_t g(t)``; its gradient is the envelope
  theorem, ``∂g/∂θ`` at the fixed ``t_peak``.

``perform`` runs the row loops of :mod:`.stick_loops` (compiled by Numba
unless :data:`.stick.FAST_SOLVERS` is False). For PyTensor's Numba backend
(nutpie) the Ops get a nopython implementation that calls the same compiled
loops, registered through PyTensor's dispatch (:func:`register_numba`).
"""

import hashlib
import math
from pathlib import Path

import numpy as np
import pytensor.tensor as pt
from pytensor.gradient import disconnected_grad
from pytensor.graph.basic import Apply
from pytensor.graph.op import Op

from . import stick
from .constants import PAPER, Constants
from .stick import HORIZON_S, Regime, peak_rows, stick_gap, stick_rows
from .stick_loops import loops

__all__ = ["StickTimeOp", "PeakTimeOp", "stick_time_tensor", "peak_gap_tensor",
           "register_numba"]


def _outside_model(v, fmin, h, p0, q):
    """Rows of a sampler proposal outside the model: ``q_s < 0`` or a non-finite value."""
    finite = np.logical_and.reduce([np.isfinite(a) for a in (v, fmin, h, p0, q)])
    return (q < 0) | ~finite


class StickTimeOp(Op):
    """Larger root of ``g(t)`` per row, and the regime (:class:`.stick.Regime`)."""

    __props__ = ("constants",)

    def __init__(self, constants):
        self.constants = constants

    def make_node(self, *inputs):
        inputs = [pt.as_tensor_variable(a, dtype="float64") for a in inputs]
        ndim = inputs[0].ndim
        t_type = pt.TensorType("float64", shape=(None,) * ndim)
        r_type = pt.TensorType("int8", shape=(None,) * ndim)
        return Apply(self, inputs, [t_type(), r_type()])

    def perform(self, node, inputs, outputs):
        v, fmin, h, p0, q = np.broadcast_arrays(*inputs)
        # A sampler proposal outside the model is a row with no slip, not an error, and
        # must leave the other rows alone: such rows are solved with harmless
        # placeholders (α ≫ 1) and marked NEVER_SLIPS.
        outside = _outside_model(v, fmin, h, p0, q)
        if np.any(outside):
            v, fmin, h, p0, q = (np.where(outside, 1.0, a) for a in (v, fmin, h, p0, q))
        t, regime = stick_rows(v, fmin, h, p0, q, self.constants)
        regime = np.where(outside, Regime.NEVER_SLIPS, regime).astype(np.int8)
        outputs[0][0] = np.where(regime == Regime.STICK_SLIP, t, 0.0)
        outputs[1][0] = regime

    def infer_shape(self, node, shapes):
        return [shapes[0], shapes[0]]

    def connection_pattern(self, node):
        return [[True, False] for _ in node.inputs]

    def pullback(self, inputs, outputs, cotangents):
        t, regime = outputs
        g_out = cotangents[0]
        ok = pt.eq(regime, Regime.STICK_SLIP)
        # Hold t fixed (no recursion into this Op) and keep log10(t) finite.
        t_fixed = pt.switch(ok, disconnected_grad(t), 1.0)
        v, fmin, h, p0, q = inputs
        g = stick_gap(t_fixed, velocity_um_s=v, force_min_N=fmin, height_m=h,
                      p_s0=p0, q_s=q, constants=self.constants)
        dg_dt = pt.grad(g.sum(), t_fixed)
        weight = pt.switch(ok, -g_out / pt.switch(ok, dg_dt, -1.0), 0.0)
        return pt.grad((disconnected_grad(weight) * g).sum(), list(inputs),
                       disconnected_inputs="ignore", return_disconnected="zero")


class PeakTimeOp(Op):
    """Time of the maximum of ``g``; used only under ``disconnected_grad``."""

    __props__ = ("constants",)

    def __init__(self, constants):
        self.constants = constants

    def make_node(self, *inputs):
        inputs = [pt.as_tensor_variable(a, dtype="float64") for a in inputs]
        out = pt.TensorType("float64", shape=(None,) * inputs[0].ndim)
        return Apply(self, inputs, [out()])

    def perform(self, node, inputs, outputs):
        v, _, h, p0, q = inputs
        outputs[0][0] = peak_rows(v, h, p0, np.maximum(q, 0.0), self.constants)

    def infer_shape(self, node, shapes):
        return [shapes[0]]

    def pullback(self, inputs, outputs, cotangents):
        # t_peak enters the likelihood only through g(t_peak), whose slope in t is
        # zero there (envelope theorem), so a zero cotangent is exact. Graph rewrites
        # that strip disconnected_grad (nutpie's) would otherwise find no gradient.
        return [pt.zeros_like(x) for x in inputs]


_OP_CACHE: dict = {}


def _op(op_class, constants):
    key = (op_class, constants)
    if key not in _OP_CACHE:
        _OP_CACHE[key] = op_class(constants)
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
    inputs = _tensor_inputs(velocity_um_s, force_min_N, height_m, p_s0, q_s)
    t, regime = _op(StickTimeOp, constants)(*inputs)
    return t, regime


def peak_gap_tensor(*, velocity_um_s, force_min_N, height_m, p_s0, q_s,
                    constants: Constants = PAPER):
    """``max_t g(t)`` as a differentiable PyTensor expression [N].

    The gradient follows the envelope theorem: at the maximum ``∂g/∂t = 0``,
    so ``d max g/dθ = ∂g/∂θ`` evaluated at the fixed ``t_peak``. The Op
    returns ``t_peak``; ``g`` is then built symbolically from the shared
    :func:`.stick.stick_gap` with ``t_peak`` held constant.
    """
    inputs = _tensor_inputs(velocity_um_s, force_min_N, height_m, p_s0, q_s)
    t_peak = disconnected_grad(_op(PeakTimeOp, constants)(*inputs))
    v, fmin, h, p0, q = inputs
    return stick_gap(t_peak, velocity_um_s=v, force_min_N=fmin, height_m=h, p_s0=p0,
                     q_s=q, constants=constants)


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
        from pytensor.link.numba.dispatch.basic import (
            numba_njit,
            register_funcify_default_op_cache_key,
        )
    except ImportError:  # a PyTensor without the Numba backend
        return False
    compiled = loops()
    if not hasattr(compiled.stick, "py_func"):  # Numba failed: the loops are interpreted
        return False
    stick_loop, peak_loop = compiled
    never = np.int8(Regime.NEVER_SLIPS)

    @register_funcify_default_op_cache_key(StickTimeOp)
    def _funcify_stick(op, node=None, **kwargs):
        c = op.constants
        radius, weight, stiffness = c.radius_m, c.weight_per_height_N_m, c.stiffness_N_m
        max_iter, rtol = stick.MAX_ITER, stick.RTOL

        @numba_njit
        def stick_time(v, fmin, h, p0, q):
            shape = v.shape
            vf, ff, hf = v.ravel().copy(), fmin.ravel().copy(), h.ravel().copy()
            pf, qf = p0.ravel().copy(), q.ravel().copy()
            outside = np.zeros(vf.size, dtype=np.bool_)
            for i in range(vf.size):
                bad = not (np.isfinite(vf[i]) and np.isfinite(ff[i]) and np.isfinite(hf[i])
                           and np.isfinite(pf[i]) and np.isfinite(qf[i])) or qf[i] < 0
                if bad:  # a proposal outside the model: no slip, harmless placeholders
                    outside[i] = True
                    vf[i], ff[i], hf[i], pf[i], qf[i] = 1.0, 1.0, 1.0, 1.0, 1.0
            t, regime = stick_loop(vf, ff, hf, pf, qf, radius, weight, stiffness, HORIZON_S,
                                   max_iter, rtol)
            for i in range(vf.size):
                if outside[i]:
                    regime[i] = never
                    t[i] = 0.0
            return t.reshape(shape), regime.reshape(shape)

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
            qf = np.maximum(q.ravel(), 0.0)
            t = peak_loop(v.ravel().copy(), h.ravel().copy(), p0.ravel().copy(), qf, radius,
                          stiffness, weight, u_floor, u_horizon, max_iter, utol)
            return t.reshape(shape)

        return peak_time, source_version()

    return True


register_numba()
