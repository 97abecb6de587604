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


#: Regula-falsi (Illinois) iterations at most for the maximum of g over log t.
PEAK_MAX_ITER = 100
#: Tolerance on ``u = ln t_peak`` (φ has slope ≈ −1, so also on φ).
PEAK_UTOL = 1e-12
#: Shortest time searched for the maximum of g [s].
PEAK_FLOOR_S = 1e-12


def _peak_phi(u, *, log_alpha, log_rate, height_m, p_s0, q_s, constants):
    """``φ(u) = log(α S D(x)) − log(kV) − u``: positive while ``g`` rises in ``u = ln t``."""
    p = p_s0 + q_s * u / LN10
    x = janssen_argument(height_m, p=p, constants=constants)
    return (log_alpha + log_janssen_force(height_m, p=p, constants=constants)
            + np.log(dlog_exprel(x)) - log_rate - u)


def solve_peak_gap(*, velocity_um_s, force_min_N, height_m, p_s0, q_s,
                   constants: Constants = PAPER):
    """Time and value of the maximum of ``g(t)`` (how near the column is to sticking).

    ``max g < 0`` means steady sliding: the strength never catches the load;
    ``max g = 0`` is the stick-slip transition (the two roots merge). For a
    concave ``g`` (``α < 1``) the maximum is where ``S′(t) = kV``, i.e. the
    root of the decreasing ``φ(u) = log(α S D(x)) − log(kV) − u`` in
    ``u = ln t``, with ``D = d log exprel/dx``. ``φ`` has slope ``≈ −1``
    (``−1 + O(α)``), so the Illinois variant of regula falsi on the bracket
    ``[ln PEAK_FLOOR_S, ln HORIZON_S]`` converges in a handful of steps
    (vectorised; Dowell & Jarratt, BIT 11, 168 (1971)). Where ``φ`` keeps
    one sign over the whole bracket the maximum is at that end.

    Returns
    -------
    t_peak_s, gap_N : ndarray
        Time of the maximum [s] (clipped to the search interval) and
        ``g(t_peak)`` [N].
    """
    v, fmin, h, p0, q = (np.asarray(a, dtype=float) for a in np.broadcast_arrays(
        velocity_um_s, force_min_N, height_m, p_s0, q_s))
    args = dict(log_alpha=np.log(np.maximum(2.0 * h * q / (constants.radius_m * LN10),
                                            1e-300)),
                log_rate=np.log(constants.stiffness_N_m * v * 1e-6),
                height_m=h, p_s0=p0, q_s=q, constants=constants)
    lo = np.full(v.shape, math.log(PEAK_FLOOR_S))
    hi = np.full(v.shape, math.log(HORIZON_S))
    with np.errstate(over="ignore"):
        f_lo, f_hi = _peak_phi(lo, **args), _peak_phi(hi, **args)
        u = np.where(f_lo <= 0, lo, hi)  # φ of one sign throughout: the maximum is at an end
        active = (f_lo > 0) & (f_hi < 0)
        kept = np.zeros(v.shape, dtype=np.int8)  # +1: hi moved last, −1: lo moved last
        for _ in range(PEAK_MAX_ITER):
            if not active.any():
                break
            trial = (lo * f_hi - hi * f_lo) / np.where(active, f_hi - f_lo, -1.0)
            trial = np.where(active, np.clip(trial, lo, hi), u)
            f = _peak_phi(trial, **args)
            move_hi = active & (f < 0)
            move_lo = active & ~(f < 0)
            # Illinois: an end kept twice in a row has its φ halved, which restores
            # superlinear convergence where plain regula falsi stalls.
            f_lo = np.where(move_hi & (kept == 1), 0.5 * f_lo, f_lo)
            f_hi = np.where(move_lo & (kept == -1), 0.5 * f_hi, f_hi)
            hi, f_hi = np.where(move_hi, trial, hi), np.where(move_hi, f, f_hi)
            lo, f_lo = np.where(move_lo, trial, lo), np.where(move_lo, f, f_lo)
            kept = np.where(move_hi, 1, np.where(move_lo, -1, kept)).astype(np.int8)
            u = np.where(active, trial, u)
            done = (np.abs(f) <= PEAK_UTOL) | (hi - lo <= PEAK_UTOL * np.maximum(1.0, np.abs(u)))
            active &= ~done
        t_peak = np.exp(u)
        gap = stick_gap(t_peak, velocity_um_s=v, force_min_N=fmin, height_m=h,
                        p_s0=p0, q_s=q, constants=constants)
    return t_peak, gap


# ---------------------------------------------------------------------------
# Compiled fast path of the two solvers, used by the Ops' perform
# ---------------------------------------------------------------------------
#
# The NumPy functions above are the source of truth. Under NUTS the Ops run
# them at every gradient evaluation, where NumPy's per-call overhead on ~20
# rows dominates (~1 ms per evaluation). The kernels below are the same
# iterations, row by row, compiled with Numba (a PyMC dependency): the
# scalar ``log exprel`` and its slope with the guards of :mod:`.special`, the
# Newton iteration of :func:`_solve` and the Illinois iteration of
# :func:`solve_peak_gap`. ``tests/test_stability.py`` checks them against
# the NumPy solvers; set ``FAST_SOLVERS = False`` to use NumPy throughout.

#: Use the compiled kernels in the Ops (falls back to NumPy if Numba fails).
FAST_SOLVERS = True
_KERNELS = None


def _compile_kernels():
    """Numba kernels ``(stick, peak)``, compiled once per process."""
    import numba

    from .special import EXPM1_CAP, SERIES_BELOW

    jit = numba.njit(cache=False)  # closures: compiled per process (~1 s)
    eps = float(np.finfo(float).eps)

    @jit
    def log_exprel(z):
        if abs(z) < SERIES_BELOW:
            z2 = z * z
            return z / 2 + z2 / 24 * (1 - z2 / 120 * (1 - z2 / 63))
        a = abs(z)
        return max(z, 0.0) + math.log(-math.expm1(-a)) - math.log(a)

    @jit
    def dlog_exprel(z):
        if abs(z) < SERIES_BELOW:
            z2 = z * z
            return 0.5 + z / 12 * (1 - z2 / 60 * (1 - z2 / 42))
        return 1 + 1 / math.expm1(min(z, EXPM1_CAP)) - 1 / z

    @jit
    def stick(v, fmin, h, p0, q, radius, weight, stiffness, horizon, max_iter, rtol):
        n = v.size
        t_out = np.zeros(n)
        regime = np.zeros(n, dtype=np.int8)
        for i in range(n):
            rate = stiffness * v[i] * 1e-6
            alpha = 2.0 * h[i] * q[i] / (radius * LN10)
            x_h = 2.0 * (p0[i] + q[i] * math.log10(horizon)) * h[i] / radius
            lf = math.log(weight * h[i]) + log_exprel(x_h)
            s_h = math.exp(lf) if lf < 709.0 else math.inf
            t = (s_h - fmin[i]) / rate
            if t <= 0:
                regime[i] = 1
                continue
            if alpha >= 1 or t > horizon:
                regime[i] = 2
                continue
            ok = True
            polish = False  # one Newton step past convergence: the NumPy solver takes
            for _ in range(max_iter):  # such steps on rows that converge first
                p = p0[i] + q[i] * math.log10(t)
                x = 2.0 * p * h[i] / radius
                s = math.exp(math.log(weight * h[i]) + log_exprel(x))
                slope = s * dlog_exprel(x) * (2.0 * h[i] * q[i] / (radius * LN10)) / t - rate
                g = s - fmin[i] - rate * t
                if g < 0 and slope >= 0:
                    ok = False
                    break
                d = slope if slope < 0 else -1.0
                step = g / d
                t_next = t - step
                if t_next <= 0:
                    ok = False
                    break
                t = t_next
                if polish:
                    break
                if abs(step) <= rtol * t + 8 * eps * (s + fmin[i]) / abs(d):
                    polish = True
            if ok:
                t_out[i] = t
            else:
                regime[i] = 1
        return t_out, regime

    @jit
    def phi(u, log_alpha, log_rate, h, p0, q, radius, weight):
        p = p0 + q * u / LN10
        x = 2.0 * p * h / radius
        return log_alpha + math.log(weight * h) + log_exprel(x) + math.log(dlog_exprel(x)) \
            - log_rate - u

    @jit
    def peak(v, h, p0, q, radius, stiffness, weight, u_floor, u_horizon, max_iter, utol):
        n = v.size
        t_out = np.empty(n)
        for i in range(n):
            log_alpha = math.log(max(2.0 * h[i] * q[i] / (radius * LN10), 1e-300))
            log_rate = math.log(stiffness * v[i] * 1e-6)
            lo, hi = u_floor, u_horizon
            f_lo = phi(lo, log_alpha, log_rate, h[i], p0[i], q[i], radius, weight)
            f_hi = phi(hi, log_alpha, log_rate, h[i], p0[i], q[i], radius, weight)
            u = lo if f_lo <= 0 else hi
            if f_lo > 0 and f_hi < 0:
                kept = 0
                for _ in range(max_iter):
                    trial = min(max((lo * f_hi - hi * f_lo) / (f_hi - f_lo), lo), hi)
                    f = phi(trial, log_alpha, log_rate, h[i], p0[i], q[i], radius, weight)
                    if f < 0:
                        if kept == 1:
                            f_lo *= 0.5
                        hi, f_hi, kept = trial, f, 1
                    else:
                        if kept == -1:
                            f_hi *= 0.5
                        lo, f_lo, kept = trial, f, -1
                    u = trial
                    if abs(f) <= utol or hi - lo <= utol * max(1.0, abs(u)):
                        break
            t_out[i] = math.exp(u)
        return t_out

    return stick, peak


def _kernels():
    global _KERNELS, FAST_SOLVERS
    if _KERNELS is None:
        try:
            _KERNELS = _compile_kernels()
        except Exception:  # no working Numba: the NumPy solvers do the work
            FAST_SOLVERS = False
            return None
    return _KERNELS


def _flat(*arrays):
    return [np.ascontiguousarray(a, dtype=float).reshape(-1) for a in arrays]


def fast_stick_time(v, fmin, h, p0, q, constants: Constants = PAPER):
    """Compiled :func:`solve_stick_time` for finite inputs with ``q ≥ 0``.

    Returns ``(t, regime)`` of the broadcast shape, ``t = 0`` where there is
    no slip (the Op's convention).
    """
    v, fmin, h, p0, q = np.broadcast_arrays(v, fmin, h, p0, q)
    shape = v.shape
    stick, _ = _kernels()
    c = constants
    t, regime = stick(*_flat(v, fmin, h, p0, q), c.radius_m, c.weight_per_height_N_m,
                      c.stiffness_N_m, HORIZON_S, MAX_ITER, RTOL)
    return t.reshape(shape), regime.reshape(shape)


def fast_peak_time(v, h, p0, q, constants: Constants = PAPER):
    """Compiled time of the maximum of ``g`` (:func:`solve_peak_gap`), ``q ≥ 0``."""
    v, h, p0, q = np.broadcast_arrays(v, h, p0, q)
    shape = v.shape
    _, peak = _kernels()
    c = constants
    t = peak(*_flat(v, h, p0, q), c.radius_m, c.stiffness_N_m, c.weight_per_height_N_m,
             math.log(PEAK_FLOOR_S), math.log(HORIZON_S), PEAK_MAX_ITER, PEAK_UTOL)
    return t.reshape(shape)


def _source_version() -> int:
    """Hash of the kernels' source files: PyTensor's on-disk Numba cache key salt,
    so that an edit of the solvers or guards never reuses stale compiled code."""
    import hashlib
    from pathlib import Path

    here = Path(__file__).resolve().parent
    digest = hashlib.sha256(b"".join((here / f).read_bytes() for f in ("stick.py",
                                                                        "special.py")))
    return int(digest.hexdigest()[:12], 16)


def _register_numba(op_class, kind):
    """Give PyTensor's Numba backend a nopython implementation of the Op.

    Without it the backend runs ``perform`` in object mode, which costs
    seconds of compilation per process and a Python call per evaluation.
    The implementation calls the same compiled kernels as ``perform``.
    """
    if not FAST_SOLVERS:
        return
    try:
        from pytensor.link.numba.dispatch.basic import (
            numba_njit,
            register_funcify_default_op_cache_key,
        )
    except ImportError:
        return
    if _kernels() is None:
        return
    stick, peak = _kernels()

    @register_funcify_default_op_cache_key(op_class)
    def _funcify(op, node=None, **kwargs):
        c = op.constants
        radius, weight, stiffness = c.radius_m, c.weight_per_height_N_m, c.stiffness_N_m
        u_floor, u_horizon = math.log(PEAK_FLOOR_S), math.log(HORIZON_S)
        never = np.int8(Regime.NEVER_SLIPS)

        if kind == "stick":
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
                t, regime = stick(vf, ff, hf, pf, qf, radius, weight, stiffness, HORIZON_S,
                                  MAX_ITER, RTOL)
                for i in range(vf.size):
                    if outside[i]:
                        regime[i] = never
                        t[i] = 0.0
                return t.reshape(shape), regime.reshape(shape)

            return stick_time, _source_version()

        @numba_njit
        def peak_time(v, fmin, h, p0, q):
            shape = v.shape
            qf = np.maximum(q.ravel(), 0.0)
            t = peak(v.ravel().copy(), h.ravel().copy(), p0.ravel().copy(), qf, radius,
                     stiffness, weight, u_floor, u_horizon, PEAK_MAX_ITER, PEAK_UTOL)
            return t.reshape(shape)

        return peak_time, _source_version()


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
            if FAST_SOLVERS and _kernels() is not None:
                t, regime = fast_stick_time(v, fmin, h, p0, q, self.constants)
            else:
                sol = solve_stick_time(velocity_um_s=v, force_min_N=fmin, height_m=h,
                                       p_s0=p0, q_s=q, constants=self.constants)
                t, regime = np.where(sol.regime == Regime.STICK_SLIP, sol.t_stick_s, 0.0), \
                    sol.regime
            regime = np.where(outside, Regime.NEVER_SLIPS, regime).astype(np.int8)
            outputs[0][0] = np.where(regime == Regime.STICK_SLIP, t, 0.0)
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

    _register_numba(StickTimeOp, "stick")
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
            finite = np.logical_and.reduce([np.all(np.isfinite(a)) for a in inputs])
            if FAST_SOLVERS and finite and _kernels() is not None:
                t_peak = fast_peak_time(v, h, p0, np.maximum(q, 0.0), self.constants)
            else:
                t_peak, _ = solve_peak_gap(velocity_um_s=v, force_min_N=fmin, height_m=h,
                                           p_s0=p0, q_s=np.maximum(q, 0.0),
                                           constants=self.constants)
            outputs[0][0] = t_peak

        def infer_shape(self, fgraph, node, shapes):
            return [shapes[0]]

        def pullback(self, inputs, outputs, cotangents):
            # t_peak enters the likelihood only through g(t_peak), whose slope in t is
            # zero there (envelope theorem), so a zero cotangent is exact. Graph rewrites
            # that strip disconnected_grad (nutpie's) would otherwise find no gradient.
            return [pt.zeros_like(x) for x in inputs]

    _register_numba(PeakTimeOp, "peak")
    return PeakTimeOp(constants)
