"""Stick-slip forward model: the stick time and the force at the slip.

Equations (2) and (3) of the paper (DESIGN.md §2). After a slip the force on
the piston is ``F_min``; while the column sticks it rises as
``F_min + k V t``; the column slips when the load reaches its strength
``S(t) = F₊₁(H; K µs(t))``, the Janssen force of eq. (1) with the aged static
friction ``µs(t) = µs0 + βs log10 t``. The stick time is the root of::

    g(t) = S(t) − F_min − k V t = 0,      F_max = F_min + k V t_stick

``S`` depends on ``K`` and ``µs`` only through ``K µs(t) = p_s0 + q_s log10 t``
with the identified products ``p_s0 = K µs0`` and ``q_s = K βs``, which are
the arguments here.

For ``α = 2 log10(e) H q_s / R < 1`` the strength grows slower than linearly
and ``g`` is concave in ``t``: it has no root (no sticking: steady sliding)
or two, and the slip is the larger root, where ``g`` falls through zero.
Newton's method on ``t`` started to the right of that root,
``t₀ = (S(t_h) − F_min)/(kV)`` with the horizon ``t_h = 10¹² s``, converges
monotonically to it; if instead it walks past the maximum of ``g`` (slope
``g′ ≥ 0`` while ``g < 0``) or below ``t = 0``, there is no root. The
outcomes are typed (:class:`Regime`), never a NaN in a likelihood:

- ``STICK_SLIP``: the larger root exists below the horizon;
- ``STEADY``: ``g < 0`` for all ``t``: the strength never catches the load;
- ``NEVER_SLIPS``: ``α ≥ 1`` (the strength can outgrow the load, outside the
  concave regime this solver is valid in) or the root lies beyond the horizon.

The NumPy solver :func:`solve_stick_time` is vectorised over rows. The
PyTensor version :func:`stick_time_tensor` wraps it in a custom Op whose
gradient is the implicit-function theorem, ``dt/dθ = −(∂g/∂θ)/(∂g/∂t)``,
built from the same symbolic ``g`` (one implementation of the physics), so
PyMC's NUTS can use it under the default backend.
"""

import math
from enum import IntEnum
from typing import NamedTuple

import numpy as np

from .backend import namespace
from .constants import PAPER, Constants
from .janssen import janssen_argument, log_janssen_force
from .special import dlog_exprel

__all__ = [
    "Regime",
    "StickSolution",
    "HORIZON_S",
    "strength",
    "stick_gap",
    "solve_stick_time",
    "stick_time_tensor",
    "solve_peak_gap",
    "peak_gap_tensor",
]

#: Longest stick time the solver looks for [s] (~30 000 years).
HORIZON_S = 1e12
#: Newton iterations at most (a double root at tangency converges linearly).
MAX_ITER = 200
#: Relative tolerance on the stick time.
RTOL = 1e-13

LN10 = math.log(10.0)


class Regime(IntEnum):
    """Typed outcome of the stick-time problem for one row."""

    STICK_SLIP = 0
    STEADY = 1
    NEVER_SLIPS = 2


class StickSolution(NamedTuple):
    """Result of :func:`solve_stick_time` (arrays of the broadcast shape).

    Attributes
    ----------
    t_stick_s : ndarray
        Stick time [s]; NaN where ``regime != STICK_SLIP``.
    force_max_N : ndarray
        Force at the slip ``F_min + k V t_stick`` [N]; NaN likewise.
    regime : ndarray of int8
        :class:`Regime` code of each row.
    """

    t_stick_s: np.ndarray
    force_max_N: np.ndarray
    regime: np.ndarray


def strength(t_s, *, height_m, p_s0, q_s, constants: Constants = PAPER):
    """Strength ``S(t) = F₊₁(H; p_s0 + q_s log10 t)`` after sticking ``t`` seconds [N]."""
    xp = namespace(t_s, height_m, p_s0, q_s)
    p = p_s0 + q_s * xp.log10(t_s)
    return xp.exp(log_janssen_force(height_m, p=p, direction=1, constants=constants))


def stick_gap(t_s, *, velocity_um_s, force_min_N, height_m, p_s0, q_s,
              constants: Constants = PAPER):
    """``g(t) = S(t) − F_min − k V t`` [N], eq. (2)–(3); the slip is its larger root.

    Parameters
    ----------
    t_s : array_like or TensorVariable
        Time since the last slip [s], positive.
    velocity_um_s : array_like or TensorVariable
        Driving velocity ``V`` [µm/s].
    force_min_N : array_like or TensorVariable
        Force after the slip ``F_min`` [N].
    height_m : array_like or TensorVariable
        Column height ``H`` [m].
    p_s0, q_s : array_like or TensorVariable
        ``K µs0`` and ``K βs`` [-].
    constants : Constants
        Geometry, densities and the probe stiffness ``k``.
    """
    load_rate = constants.stiffness_N_m * velocity_um_s * 1e-6
    return strength(t_s, height_m=height_m, p_s0=p_s0, q_s=q_s, constants=constants) - (
        force_min_N + load_rate * t_s
    )


def _gap_and_slope(t, load_rate, force_min, height, p_s0, q_s, constants):
    """``g(t)`` and ``∂g/∂t`` in NumPy, sharing one evaluation of ``S``."""
    log10_t = np.log10(t)
    p = p_s0 + q_s * log10_t
    s = np.exp(log_janssen_force(height, p=p, direction=1, constants=constants))
    x = janssen_argument(height, p=p, constants=constants)
    ds_dt = s * dlog_exprel(x) * (2.0 * height * q_s / (constants.radius_m * LN10)) / t
    g = s - force_min - load_rate * t
    return g, ds_dt - load_rate, s


def solve_stick_time(*, velocity_um_s, force_min_N, height_m, p_s0, q_s,
                     constants: Constants = PAPER) -> StickSolution:
    """Stick time and ``F_max`` of the stick-slip cycle, vectorised over rows.

    Parameters
    ----------
    velocity_um_s : array_like
        Driving velocity ``V`` [µm/s], positive.
    force_min_N : array_like
        Force after the slip ``F_min`` [N], positive.
    height_m : array_like
        Column height ``H`` [m], positive.
    p_s0 : array_like
        ``K µs0``, strength parameter at ``t = 1 s`` [-].
    q_s : array_like
        ``K βs``, aging per decade of ``t`` [-], non-negative.
    constants : Constants
        Geometry, densities and the probe stiffness ``k``.

    Returns
    -------
    StickSolution
        ``t_stick_s`` and ``force_max_N`` (NaN where there is no slip) and
        ``regime``. The root is found to ``RTOL`` relative, or to the
        rounding noise of ``g`` where that is larger.

    Raises
    ------
    ValueError
        If ``q_s < 0`` (a strength that weakens with time is outside the
        model) or an input is not finite.
    """
    v, fmin, h, p0, q = (np.asarray(a, dtype=float) for a in np.broadcast_arrays(
        velocity_um_s, force_min_N, height_m, p_s0, q_s))
    if not all(np.all(np.isfinite(a)) for a in (v, fmin, h, p0, q)):
        raise ValueError("solve_stick_time: inputs must be finite")
    if np.any(q < 0):
        raise ValueError("solve_stick_time: q_s = K·βs must be non-negative")
    with np.errstate(over="ignore"):  # S(horizon) = inf just means "never slips"
        return _solve(v, fmin, h, p0, q, constants)


def _solve(v, fmin, h, p0, q, constants):
    load_rate = constants.stiffness_N_m * v * 1e-6
    alpha = 2.0 * h * q / (constants.radius_m * LN10)

    strength_h = strength(HORIZON_S, height_m=h, p_s0=p0, q_s=q, constants=constants)
    t = (strength_h - fmin) / load_rate  # g(t) <= 0 here: right of every root
    steady = t <= 0
    never = (alpha >= 1) | (t > HORIZON_S)
    active = ~(steady | never)
    t = np.where(active, t, 1.0)
    for _ in range(MAX_ITER):
        g, slope, s = _gap_and_slope(t, load_rate, fmin, h, p0, q, constants)
        # Walking left past the maximum of g while g < 0: no root at all.
        passed_peak = active & (g < 0) & (slope >= 0)
        step = np.where(active & ~passed_peak, g / np.where(slope < 0, slope, -1.0), 0.0)
        t_next = t - step
        below_zero = active & ~passed_peak & (t_next <= 0)
        lost = passed_peak | below_zero
        steady |= lost
        active &= ~lost
        t = np.where(active, t_next, t)
        noise = 8 * np.finfo(float).eps * (s + fmin) / np.abs(np.where(slope < 0, slope, -1.0))
        if np.all(~active | (np.abs(step) <= RTOL * t + noise)):
            break

    regime = np.full(t.shape, Regime.STICK_SLIP, dtype=np.int8)
    regime[steady] = Regime.STEADY
    regime[never] = Regime.NEVER_SLIPS
    t_stick = np.where(active, t, np.nan)
    return StickSolution(t_stick, fmin + load_rate * t_stick, regime)


#: Bisection steps for the maximum of g over log t (width 55 → 1e-14).
PEAK_BISECTIONS = 52
#: Shortest time searched for the maximum of g [s].
PEAK_FLOOR_S = 1e-12


def solve_peak_gap(*, velocity_um_s, force_min_N, height_m, p_s0, q_s,
                   constants: Constants = PAPER):
    """Time and value of the maximum of ``g(t)`` (how near the column is to sticking).

    ``max g < 0`` means steady sliding: the strength never catches the load;
    ``max g = 0`` is the stick-slip transition (the two roots merge). For a
    concave ``g`` (``α < 1``) the maximum is where ``S′(t) = kV``, i.e. the
    root of the decreasing ``φ(u) = log(α S D(x)) − log(kV) − u`` in
    ``u = ln t``, with ``D = d log exprel/dx``; it is found by bisection on
    ``[PEAK_FLOOR_S, HORIZON_S]`` (vectorised, a fixed number of steps).

    Returns
    -------
    t_peak_s, gap_N : ndarray
        Time of the maximum [s] (clipped to the search interval) and
        ``g(t_peak)`` [N].
    """
    v, fmin, h, p0, q = (np.asarray(a, dtype=float) for a in np.broadcast_arrays(
        velocity_um_s, force_min_N, height_m, p_s0, q_s))
    log_rate = np.log(constants.stiffness_N_m * v * 1e-6)
    alpha = np.maximum(2.0 * h * q / (constants.radius_m * LN10), 1e-300)
    lo = np.full(v.shape, math.log(PEAK_FLOOR_S))
    hi = np.full(v.shape, math.log(HORIZON_S))
    with np.errstate(over="ignore"):
        for _ in range(PEAK_BISECTIONS):
            u = 0.5 * (lo + hi)
            p = p0 + q * u / LN10
            x = janssen_argument(h, p=p, constants=constants)
            phi = (np.log(alpha) + log_janssen_force(h, p=p, constants=constants)
                   + np.log(dlog_exprel(x)) - log_rate - u)
            rising = phi > 0
            lo = np.where(rising, u, lo)
            hi = np.where(rising, hi, u)
        t_peak = np.exp(0.5 * (lo + hi))
        gap = stick_gap(t_peak, velocity_um_s=v, force_min_N=fmin, height_m=h,
                        p_s0=p0, q_s=q, constants=constants)
    return t_peak, gap


_OP_CACHE: dict = {}


def stick_time_tensor(*, velocity_um_s, force_min_N, height_m, p_s0, q_s,
                      constants: Constants = PAPER):
    """Stick time as a differentiable PyTensor expression.

    Same arguments as :func:`solve_stick_time` (tensors or arrays). Returns
    ``(t_stick_s, regime)``: rows without a slip have ``t_stick_s = 0``
    (so ``F_max = F_min``, the zero-amplitude limit) and zero gradient; the
    regime output carries no gradient. The gradient of ``t_stick_s`` is the
    implicit-function-theorem one.
    """
    import pytensor.tensor as pt

    inputs = pt.broadcast_arrays(*(pt.as_tensor_variable(a, dtype="float64") for a in (
        velocity_um_s, force_min_N, height_m, p_s0, q_s)))
    key = constants
    if key not in _OP_CACHE:
        _OP_CACHE[key] = _make_stick_op(constants)
    t, regime = _OP_CACHE[key](*inputs)
    return t, regime


def _make_stick_op(constants: Constants):
    import pytensor.tensor as pt
    from pytensor.gradient import disconnected_grad
    from pytensor.graph.basic import Apply
    from pytensor.graph.op import Op

    class StickTimeOp(Op):
        """Larger root of ``g(t)``; perform is the vectorised NumPy solver."""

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
            # A sampler proposal outside the model (q_s < 0 or a non-finite value) is a
            # row with no slip, not an error, and must leave the other rows alone: such
            # rows are solved with harmless placeholders (α ≫ 1) and marked NEVER_SLIPS.
            finite = np.logical_and.reduce([np.isfinite(a) for a in (v, fmin, h, p0, q)])
            outside = (q < 0) | ~finite
            if np.any(outside):
                v, fmin, h, p0, q = (np.where(outside, 1.0, a) for a in (v, fmin, h, p0, q))
            sol = solve_stick_time(velocity_um_s=v, force_min_N=fmin, height_m=h,
                                   p_s0=p0, q_s=q, constants=self.constants)
            regime = np.where(outside, Regime.NEVER_SLIPS, sol.regime).astype(np.int8)
            outputs[0][0] = np.where(regime == Regime.STICK_SLIP, sol.t_stick_s, 0.0)
            outputs[1][0] = regime

        def infer_shape(self, fgraph, node, shapes):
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

    return StickTimeOp(constants)


def peak_gap_tensor(*, velocity_um_s, force_min_N, height_m, p_s0, q_s,
                    constants: Constants = PAPER):
    """``max_t g(t)`` as a differentiable PyTensor expression [N].

    The gradient follows the envelope theorem: at the maximum ``∂g/∂t = 0``,
    so ``d max g/dθ = ∂g/∂θ`` evaluated at the fixed ``t_peak``. The Op
    returns ``t_peak``; ``g`` is then built symbolically from the shared
    :func:`stick_gap` with ``t_peak`` held constant.
    """
    import pytensor.tensor as pt
    from pytensor.gradient import disconnected_grad

    inputs = pt.broadcast_arrays(*(pt.as_tensor_variable(a, dtype="float64") for a in (
        velocity_um_s, force_min_N, height_m, p_s0, q_s)))
    key = ("peak", constants)
    if key not in _OP_CACHE:
        _OP_CACHE[key] = _make_peak_op(constants)
    t_peak = disconnected_grad(_OP_CACHE[key](*inputs))
    v, fmin, h, p0, q = inputs
    return stick_gap(t_peak, velocity_um_s=v, force_min_N=fmin, height_m=h, p_s0=p0,
                     q_s=q, constants=constants)


def _make_peak_op(constants: Constants):
    import pytensor.tensor as pt
    from pytensor.graph.basic import Apply
    from pytensor.graph.op import Op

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
            v, fmin, h, p0, q = inputs
            t_peak, _ = solve_peak_gap(velocity_um_s=v, force_min_N=fmin, height_m=h,
                                       p_s0=p0, q_s=np.maximum(q, 0.0),
                                       constants=self.constants)
            outputs[0][0] = t_peak

        def infer_shape(self, fgraph, node, shapes):
            return [shapes[0]]

    return PeakTimeOp(constants)
