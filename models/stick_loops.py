"""The stick-time solver loops, written once and run interpreted or compiled.

Two scalar iterations over the rows of a stick-slip problem (DESIGN.md §2,
eqs. 2–3; the physics and the regimes are described in :mod:`.stick`):

- :func:`stick` and :func:`slider`: Newton's method on ``g(t) = S(t) − F_min −
  kVt`` started right of the larger root, with the typed outcomes of
  :class:`.stick.Regime`. The row driver (:func:`_rows`) and the iteration
  (:func:`_newton`) are written once and take the strength law ``S(t), dS/dt``
  as arguments: the Janssen column's ``F₊₁(H; K µs(t))`` or the slider's ``F_N
  µs(t)``;
- :func:`peak`: the Illinois variant of regula falsi for the maximum of ``g``
  (Dowell & Jarratt, BIT 11, 168 (1971));
- :func:`margin`: the strength scatter's threshold of sticking,
  ``ε_min = min_t [log(F_min + kVt) − log S(t)]`` (a row whose strength ``S(t) e^ε``
  has ``ε < ε_min`` never catches its load), by Illinois on its slope in ``u = ln t``,
  with the envelope theorem's gradient; the steady rows' likelihood
  (:func:`.stick.margin_rows`);
- :func:`continued` and :func:`peak_gap`: the two fused per-row quantities a
  column stick-slip likelihood needs (the stick time continued through the
  transition, :func:`.stick.continued_stick_time`, and ``max g``), each with its
  gradient in closed form by the chain rule through the root, ``t_peak``,
  ``g(t_peak)`` and ``g″(t_peak)``; the continuation skips the peak search on
  rows whose root lies far beyond it (:data:`.stick.FAR_EXCESS`). One Op each
  (:class:`.stick_ops.FusedRowsOp`): the symbolic composition they replace was
  ~900 of a stick-slip model's ~1070 graph nodes, 2 s of its 3 s compile and
  60 % of its gradient's cost.

They are plain module-level functions that call each other by name. Run as
they are (:func:`interpreted_loops`), they are the reference, and the fallback
where Numba does not work; :func:`loops` runs the same code objects compiled by
``numba.njit``, each resolving the names it calls among the compiled copies
(:func:`compiled_loops`). The entry points (:class:`Loops`) are compiled with
``cache=True``: Numba's own on-disk cache keeps their machine code across
processes (``NUMBA_CACHE_DIR``, set by :mod:`.kernel_cache` under the user
cache unless the user has set it; never inside the repository), so a process
loads them in a fraction of a second instead of compiling them for 1–1.5 s
(4–5 s of CPU on a loaded machine). The ``log exprel`` they evaluate is
:func:`.special.log_exprel_formula`, the same function
:func:`.special.log_exprel` runs on arrays and tensors, and α is
:func:`.friction.aging_exponent_of_product`.

Convergence rule (one, for every path): a Newton step ``|Δt| ≤ RTOL·t +
8 ε (S + F_min)/|g′|`` (the relative tolerance, or the rounding noise of
``g`` where larger) ends the iteration after one more, polishing step.
"""

import math
import types
from typing import NamedTuple

import numpy as np

from .friction import aging_exponent_of_product
from .kernel_cache import use_cache_directory
from .special import (
    d2log_exprel_formula,
    d3log_exprel_formula,
    dlog_exprel_formula,
    log_exprel_formula,
)

__all__ = ["Loops", "loops", "interpreted_loops", "compiled_loops", "KERNELS",
           "EXP_OVERFLOW_AT"]

#: ``exp`` of an argument above this is taken as ``inf`` (the float64 overflow is at
#: ≈ 709.78; plain Python raises there, Numba returns ``inf``: both paths now agree).
EXP_OVERFLOW_AT = 709.0

LN10 = math.log(10.0)
EPS = float(np.finfo(float).eps)


class Loops(NamedTuple):
    """The row loops (entry points; their arguments below).

    ``stick(v, fmin, h, p0, q, k, radius, weight, horizon, max_iter, rtol) ->
    (t, regime, jac)`` over 1-d float arrays (``V`` [µm/s], ``F_min`` [N], ``H``
    [m], ``p_s0``, ``q_s``, the probe stiffness ``k`` [N/m] per row; the column
    radius [m], its weight per height [N/m], the horizon [s]), with ``t = 0``
    where the regime is not stick-slip and ``jac[j]`` the implicit-function
    derivative of ``t`` in input ``j`` of ``(V, F_min, H, p_s0, q_s, k)`` (0
    without a slip); ``slider(v, fmin, normal_load, mu0, beta, k, radius,
    weight, horizon, max_iter, rtol)``, the same for a slider on a spring
    (``F_N`` [N], ``µs0``, ``βs``; radius and weight unused); ``peak(v, h, p0,
    q, radius, stiffness, weight, u_floor, u_horizon, max_iter, utol) ->
    (t_peak, g′, g″, g‴, jac)``; ``continued`` and ``peak_gap`` (see their
    functions). A row with a non-finite input or an aging rate below 0 is
    ``NEVER_SLIPS``.
    """

    stick: object
    peak: object
    slider: object
    continued: object
    peak_gap: object
    margin: object


def _where(condition, a, b):
    return a if condition else b


def _absolute(x):
    return abs(x)


def _maximum(a, b):
    return a if a > b else b


def _minimum(a, b):
    return a if a < b else b


def _log(x):
    # math.log raises on x ≤ 0 in Python; NaN / −inf as in NumPy and Numba instead.
    if x > 0:
        return math.log(x)
    return -math.inf if x == 0 else math.nan


def _exp(x):
    return math.exp(x) if x < EXP_OVERFLOW_AT else math.inf


def _expm1(x):
    return math.expm1(x) if x < EXP_OVERFLOW_AT else math.inf


def _log_exprel(z):
    return log_exprel_formula(z, _where, _absolute, _maximum, _log, _expm1)


def _dlog_exprel(z):
    return dlog_exprel_formula(z, _where, _absolute, _minimum, _expm1)


def _d2log_exprel(z):
    return d2log_exprel_formula(z, _where, _absolute, _exp, _expm1)


def _d3log_exprel(z):
    return d3log_exprel_formula(z, _where, _absolute, _exp, _expm1)


def _column_strength(t, h, p0, q, radius, log_weight, alpha):
    # S(t) = F₊₁(H; p0 + q log10 t) and dS/dt = S·D(x)·α/t (DESIGN.md §2).
    x = 2.0 * (p0 + q * _log(t) / LN10) * h / radius
    s = _exp(log_weight + _log_exprel(x))
    return s, s * _dlog_exprel(x) * alpha / t


def _column_partials(t, h, p0, q, radius, log_weight, unused):
    # ∂S/∂H, ∂S/∂p_s0, ∂S/∂q_s at fixed t: S = wH·exprel(x), x = 2(p0 + q log10 t)H/R.
    lt = _log(t) / LN10
    x = 2.0 * (p0 + q * lt) * h / radius
    s = _exp(log_weight + _log_exprel(x))
    sd = s * _dlog_exprel(x) * 2.0 * h / radius
    return s * (1.0 + _dlog_exprel(x) * x) / h, sd, sd * lt


def _column_start(fmin, rate, h, p0, q, radius, weight, log_horizon):
    # t₀ = (S(horizon) − F_min)/(kV), right of the roots; α ≥ 1 never slips.
    alpha = aging_exponent_of_product(h, q, radius)
    log_weight = _log(weight * h)
    x_h = 2.0 * (p0 + q * log_horizon) * h / radius
    t = (_exp(log_weight + _log_exprel(x_h)) - fmin) / rate
    return t, alpha >= 1, radius, log_weight, alpha


def _slider_strength(t, normal_load, mu0, beta, unused_a, unused_b, unused_c):
    # S(t) = F_N (µs0 + βs log10 t) and dS/dt = F_N βs / (t ln 10).
    return normal_load * (mu0 + beta * _log(t) / LN10), normal_load * beta / (t * LN10)


def _slider_partials(t, normal_load, mu0, beta, unused_a, unused_b, unused_c):
    # ∂S/∂F_N, ∂S/∂µs0, ∂S/∂βs at fixed t.
    lt = _log(t) / LN10
    return mu0 + beta * lt, normal_load, normal_load * lt


def _slider_start(fmin, rate, normal_load, mu0, beta, unused_radius, unused_weight,
                 log_horizon):
    # The slider's strength F_N(µs0 + βs log10 t) grows slower than any power of t,
    # so g is concave for every βs ≥ 0: no α ≥ 1 case.
    t = (normal_load * (mu0 + beta * log_horizon) - fmin) / rate
    return t, False, 0.0, 0.0, 0.0


#: The strength laws :func:`_rows` and :func:`_newton` take (an integer, not the law's
#: functions: a compiled function passed as an argument makes Numba's cache refuse the
#: caller, "dynamic globals").
_COLUMN, _SLIDER = 0, 1


def _strength_of(law, t, a, b, c, d, e, f):
    """``(S, dS/dt)`` of ``law`` (:data:`_COLUMN` or :data:`_SLIDER`)."""
    if law == _COLUMN:
        return _column_strength(t, a, b, c, d, e, f)
    return _slider_strength(t, a, b, c, d, e, f)


def _partials_of(law, t, a, b, c, d, e, f):
    """``∂S/∂(a, b, c)`` of ``law`` at fixed ``t``."""
    if law == _COLUMN:
        return _column_partials(t, a, b, c, d, e, f)
    return _slider_partials(t, a, b, c, d, e, f)


def _start_of(law, fmin, rate, a, b, c, radius, weight, log_horizon):
    """Newton's start ``t₀``, whether the row never slips, and the law's ``d, e, f``."""
    if law == _COLUMN:
        return _column_start(fmin, rate, a, b, c, radius, weight, log_horizon)
    return _slider_start(fmin, rate, a, b, c, radius, weight, log_horizon)


def _newton(t, fmin, rate, a, b, c, d, e, f, max_iter, rtol, law):
    """The Newton iteration from the right on g(t) = S(t) − F_min − rate·t, for one
    strength law (:func:`_strength_of`) ``S(t), dS/dt``: written once."""
    polish = False
    for _ in range(max_iter):
        s, ds = _strength_of(law, t, a, b, c, d, e, f)
        slope = ds - rate
        g = s - fmin - rate * t
        if g < 0 and slope >= 0:  # walked left past the maximum of g: no root
            return t, False
        dd = slope if slope < 0 else -1.0
        step = g / dd
        t_next = t - step
        if t_next <= 0:
            return t, False
        t = t_next
        if polish:
            break
        if abs(step) <= rtol * t + 8 * EPS * (s + fmin) / abs(dd):
            polish = True
    return t, True


def _rows(v, fmin, a, b, c, k, radius, weight, horizon, max_iter, rtol, law):
    """The row driver of one strength law, written once: start, typed outcomes,
    Newton, and the implicit-function gradient ``dt/dθ = −(∂g/∂θ)/(∂g/∂t)``."""
    n = v.size
    t_out = np.zeros(n)
    regime = np.zeros(n, dtype=np.int8)
    jac = np.zeros((6, n))
    log_horizon = _log(horizon) / LN10
    for i in range(n):
        finite = (np.isfinite(v[i]) and np.isfinite(fmin[i]) and np.isfinite(a[i])
                  and np.isfinite(b[i]) and np.isfinite(c[i]) and np.isfinite(k[i]))
        if not finite or c[i] < 0:
            # a sampler's proposal outside the model (no aging rate below 0):
            # no slip, not an error, and the other rows are left alone
            regime[i] = 2  # NEVER_SLIPS
            continue
        rate = k[i] * v[i] * 1e-6
        t, never, d, e, f = _start_of(law, fmin[i], rate, a[i], b[i], c[i], radius, weight,
                                     log_horizon)
        if t <= 0:
            regime[i] = 1  # STEADY: the strength never catches the load
            continue
        if never or t > horizon:
            regime[i] = 2  # NEVER_SLIPS
            continue
        t, ok = _newton(t, fmin[i], rate, a[i], b[i], c[i], d, e, f, max_iter, rtol, law)
        if not ok:
            regime[i] = 1
            continue
        t_out[i] = t
        slope = _strength_of(law, t, a[i], b[i], c[i], d, e, f)[1] - rate  # ∂g/∂t < 0
        ds_a, ds_b, ds_c = _partials_of(law, t, a[i], b[i], c[i], d, e, f)
        jac[0, i] = k[i] * 1e-6 * t / slope  # ∂g/∂V = −k t
        jac[1, i] = 1.0 / slope  # ∂g/∂F_min = −1
        jac[2, i] = -ds_a / slope
        jac[3, i] = -ds_b / slope
        jac[4, i] = -ds_c / slope
        jac[5, i] = v[i] * 1e-6 * t / slope  # ∂g/∂k = −V t
    return t_out, regime, jac


def stick(v, fmin, h, p0, q, k, radius, weight, horizon, max_iter, rtol):
    """The column's rows (:func:`_rows` with the Janssen strength law)."""
    return _rows(v, fmin, h, p0, q, k, radius, weight, horizon, max_iter, rtol, _COLUMN)


def slider(v, fmin, normal_load, mu0, beta, k, radius, weight, horizon, max_iter, rtol):
    """A slider's rows (:func:`_rows` with the slider's strength law)."""
    return _rows(v, fmin, normal_load, mu0, beta, k, radius, weight, horizon, max_iter, rtol,
                _SLIDER)


def _phi(u, log_alpha, log_rate, h, p0, q, radius, weight):
    # φ(u) = log(α S D(x)) − log(kV) − u, positive while g rises in u = ln t.
    x = 2.0 * (p0 + q * u / LN10) * h / radius
    return (log_alpha + _log(weight * h) + _log_exprel(x) + _log(_dlog_exprel(x))
            - log_rate - u)


def _slopes(t, v, h, p0, q, radius, weight, stiffness, jac, i):
    # g′(t), g″(t), g‴(t) of the column law, and the partial derivatives of g′ and
    # g″ in (V, F_min, H, p_s0, q_s) at fixed t, into jac[0, :, i] and jac[1, :, i].
    # In u = ln t, with ψ = dg/du = αSD − kVt, ψ_u = α²S(D² + D′) − kVt and ψ_uu =
    # α³S(D(D² + D′) + 2DD′ + D″) − kVt (D, D′, D″ the first three derivatives of
    # log exprel at x): g′ = ψ/t, g″ = (ψ_u − ψ)/t², g‴ = (ψ_uu − 3ψ_u + 2ψ)/t³.
    a = 2.0 * h / radius
    lt = _log(t) / LN10
    x = a * (p0 + q * lt)
    alpha = a * q / LN10
    s = _exp(_log(weight * h) + _log_exprel(x))
    d, d1, d2 = _dlog_exprel(x), _d2log_exprel(x), _d3log_exprel(x)
    e, ex = d * d + d1, 2.0 * d * d1 + d2
    rt = stiffness * v * 1e-6 * t
    psi = alpha * s * d - rt
    psi_u = alpha * alpha * s * e - rt
    psi_uu = alpha * alpha * alpha * s * (d * e + ex) - rt
    # ∂ψ/∂θ and ∂ψ_u/∂θ for θ = V, F_min, H, p_s0, q_s (∂x/∂H = x/H, ∂α/∂H = α/H,
    # ∂x/∂q_s = a log10 t, ∂α/∂q_s = a/ln 10; F_min enters neither).
    dpsi_v = -stiffness * 1e-6 * t
    dpsi_h = alpha * s / h * (2.0 * d + x * e)
    dpsi_p = alpha * s * a * e
    dpsi_q = a / LN10 * s * d + alpha * s * a * lt * e
    dpsiu_h = alpha * alpha * s / h * (3.0 * e + x * (d * e + ex))
    dpsiu_p = alpha * alpha * s * a * (d * e + ex)
    dpsiu_q = 2.0 * alpha * a / LN10 * s * e + alpha * alpha * s * a * lt * (d * e + ex)
    jac[0, 0, i] = dpsi_v / t
    jac[0, 1, i] = 0.0
    jac[0, 2, i] = dpsi_h / t
    jac[0, 3, i] = dpsi_p / t
    jac[0, 4, i] = dpsi_q / t
    t2 = t * t
    jac[1, 0, i] = 0.0  # −kVt is linear in t: g″ does not see V
    jac[1, 1, i] = 0.0
    jac[1, 2, i] = (dpsiu_h - dpsi_h) / t2
    jac[1, 3, i] = (dpsiu_p - dpsi_p) / t2
    jac[1, 4, i] = (dpsiu_q - dpsi_q) / t2
    return psi / t, (psi_u - psi) / t2, (psi_uu - 3.0 * psi_u + 2.0 * psi) / (t2 * t)


#: The functions :func:`_illinois` searches (an integer, as :data:`_COLUMN`): ``φ`` of
#: the peak of ``g`` (:func:`_phi`) and ``−ψ`` of the strength margin (:func:`_margin_slope`).
_PEAK, _MARGIN = 0, 1


def _falling(kind, u, a, b, c, d, e, f, g):
    """The function of ``u = ln t`` :func:`_illinois` brings to zero, falling through it."""
    if kind == _PEAK:
        return _phi(u, a, b, c, d, e, f, g)
    return -_margin_slope(u, a, b, c, d, e, f, g)


def _illinois(kind, lo, hi, f_lo, f_hi, a, b, c, d, e, f, g, max_iter, utol):
    """The zero of :func:`_falling` between ``lo`` (value ``f_lo > 0``) and ``hi``
    (``f_hi < 0``) by the Illinois variant of regula falsi (Dowell & Jarratt, BIT 11,
    168 (1971)): an end kept twice in a row has its value halved, which restores
    superlinear convergence where plain regula falsi stalls. Written once for the peak
    of ``g`` and the strength margin."""
    u = lo
    kept = 0  # +1: hi moved last, −1: lo moved last
    for _ in range(max_iter):
        trial = min(max((lo * f_hi - hi * f_lo) / (f_hi - f_lo), lo), hi)
        value = _falling(kind, trial, a, b, c, d, e, f, g)
        if value < 0:
            if kept == 1:
                f_lo *= 0.5
            hi, f_hi, kept = trial, value, 1
        else:
            if kept == -1:
                f_hi *= 0.5
            lo, f_lo, kept = trial, value, -1
        u = trial
        if abs(value) <= utol or hi - lo <= utol * max(1.0, abs(u)):
            break
    return u


def _peak_row(v, h, p0, q, radius, stiffness, weight, u_floor, u_horizon, max_iter, utol,
             jac, i):
    # t_peak of one row by Illinois on φ(u), and g′, g″, g‴ there (slopes into jac[:, :, i])
    q_search = _maximum(q, 0.0)  # the search needs α ≥ 0; the slopes take q as is
    log_alpha = _log(_maximum(aging_exponent_of_product(h, q_search, radius), 1e-300))
    log_rate = _log(stiffness * v * 1e-6)
    lo, hi = u_floor, u_horizon
    f_lo = _phi(lo, log_alpha, log_rate, h, p0, q_search, radius, weight)
    f_hi = _phi(hi, log_alpha, log_rate, h, p0, q_search, radius, weight)
    u = lo if f_lo <= 0 else hi  # φ of one sign throughout: the maximum is at an end
    if f_lo > 0 and f_hi < 0:
        u = _illinois(_PEAK, lo, hi, f_lo, f_hi, log_alpha, log_rate, h, p0, q_search, radius,
                      weight, max_iter, utol)
    t = math.exp(u)
    d1, d2, d3 = _slopes(t, v, h, p0, q, radius, weight, stiffness, jac, i)
    return t, d1, d2, d3


def peak(v, h, p0, q, radius, stiffness, weight, u_floor, u_horizon, max_iter, utol):
    n = v.size
    t_out = np.empty(n)
    d1_out = np.empty(n)
    d2_out = np.empty(n)
    d3_out = np.empty(n)
    jac = np.empty((2, 5, n))
    for i in range(n):
        t_out[i], d1_out[i], d2_out[i], d3_out[i] = _peak_row(
            v[i], h[i], p0[i], q[i], radius, stiffness, weight, u_floor, u_horizon,
            max_iter, utol, jac, i)
    return t_out, d1_out, d2_out, d3_out, jac


def _gap_partials(t, v, fmin, h, p0, q, radius, weight, stiffness, out):
    # g(t) = S(t) − F_min − kVt and ∂g/∂(V, F_min, H, p_s0, q_s) at fixed t (into out);
    # returns (g, g′)
    log_weight = _log(weight * h)
    rate = stiffness * v * 1e-6
    alpha = aging_exponent_of_product(h, q, radius)
    s, ds = _column_strength(t, h, p0, q, radius, log_weight, alpha)
    ds_h, ds_p, ds_q = _column_partials(t, h, p0, q, radius, log_weight, 0.0)
    out[0] = -stiffness * 1e-6 * t
    out[1] = -1.0
    out[2] = ds_h
    out[3] = ds_p
    out[4] = ds_q
    return s - fmin - rate * t, ds - rate


def peak_gap(v, fmin, h, p0, q, radius, stiffness, weight, u_floor, u_horizon, max_iter,
             utol):
    # max_t g(t) per row and its envelope-theorem gradient ∂g/∂θ at the fixed t_peak
    n = v.size
    gap = np.empty(n)
    jac = np.empty((5, n))
    slope_jac = np.empty((2, 5, 1))
    partial = np.empty(5)
    for i in range(n):
        t = _peak_row(v[i], h[i], p0[i], q[i], radius, stiffness, weight, u_floor,
                     u_horizon, max_iter, utol, slope_jac, 0)[0]
        gap[i] = _gap_partials(t, v[i], fmin[i], h[i], p0[i], q[i], radius, weight,
                              stiffness, partial)[0]
        for j in range(5):
            jac[j, i] = partial[j]
    return gap, jac


def _margin_slope(u, v, fmin, h, p0, q, radius, stiffness):
    # ψ(u) = d/du [log(F_min + kVt) − log S(t)] = kVt/(F_min + kVt) − α D(x), t = e^u
    rt = stiffness * v * 1e-6 * _exp(u)
    x = 2.0 * (p0 + q * u / LN10) * h / radius
    return rt / (fmin + rt) - aging_exponent_of_product(h, q, radius) * _dlog_exprel(x)


def margin(v, fmin, h, p0, q, radius, stiffness, weight, u_floor, u_horizon, max_iter, utol):
    # ε_min = min_t [log(F_min + kVt) − log S(t)] per row (the strength scatter's
    # threshold of sticking) by Illinois on ψ(u), and its envelope-theorem gradient
    # ∂/∂(V, F_min, H, p_s0, q_s) at the fixed minimiser
    n = v.size
    out = np.empty(n)
    jac = np.empty((5, n))
    for i in range(n):
        lo, hi = u_floor, u_horizon
        f_lo = _margin_slope(lo, v[i], fmin[i], h[i], p0[i], q[i], radius, stiffness)
        f_hi = _margin_slope(hi, v[i], fmin[i], h[i], p0[i], q[i], radius, stiffness)
        u = hi if f_hi <= 0 else lo  # ψ of one sign throughout: the minimum at an end
        if f_lo < 0 and f_hi > 0:
            # −ψ falls through zero at the minimiser, as φ at the peak
            u = _illinois(_MARGIN, lo, hi, -f_lo, -f_hi, v[i], fmin[i], h[i], p0[i], q[i],
                          radius, stiffness, max_iter, utol)
        t = math.exp(u)
        load = fmin[i] + stiffness * v[i] * 1e-6 * t
        log_weight = _log(weight * h[i])
        x = 2.0 * (p0[i] + q[i] * u / LN10) * h[i] / radius
        out[i] = _log(load) - (log_weight + _log_exprel(x))
        # ∂ log S/∂(H, p_s0, q_s) at fixed t: (1 + D x)/H, D·2H/R, D·2H/R·log10 t
        d = _dlog_exprel(x)
        jac[0, i] = stiffness * 1e-6 * t / load
        jac[1, i] = 1.0 / load
        jac[2, i] = -(1.0 + d * x) / h[i]
        jac[3, i] = -d * 2.0 * h[i] / radius
        jac[4, i] = -d * 2.0 * h[i] / radius * u / LN10
    return out, jac


def continued(v, fmin, h, p0, q, radius, stiffness, weight, horizon, max_iter, rtol,
              u_floor, u_horizon, peak_max_iter, utol, end_factor, smooth_rel,
              saturate_at, far_excess):
    # The stick time continued through the transition (stick.continued_stick_time of
    # the root, t_peak, G = g(t_peak) and c = −g″(t_peak)) and its gradient in
    # (V, F_min, H, p_s0, q_s), in closed form by the chain rule through those four.
    n = v.size
    k = np.full(n, stiffness)
    t_root, regime, jac_root = stick(v, fmin, h, p0, q, k, radius, weight, horizon,
                                     max_iter, rtol)
    t_out = np.zeros(n)
    jac = np.zeros((5, n))
    slope_jac = np.empty((2, 5, 1))
    partial = np.empty(5)
    dtp = np.empty(5)
    for i in range(n):
        if regime[i] == 2:  # NEVER_SLIPS: t = 0, no gradient
            continue
        stick_row = regime[i] == 0
        if stick_row:
            # Far beyond the peak (D > far_excess·δ) the continuation is the root to
            # rounding (exp(−D²/δ²) < 1e-27): g′ < 0 at t_root/(1 + far_excess·s)
            # puts t_peak left of it (g is concave), with no search for the peak.
            t_test = t_root[i] / (1.0 + far_excess * smooth_rel)
            log_weight = _log(weight * h[i])
            slope = _column_strength(t_test, h[i], p0[i], q[i], radius, log_weight,
                                    aging_exponent_of_product(h[i], q[i], radius))[1] \
                - stiffness * v[i] * 1e-6
            if slope < 0:
                t_out[i] = t_root[i]
                for j in range(5):
                    jac[j, i] = jac_root[j, i]
                continue
        t0, d1, d2, d3 = _peak_row(v[i], h[i], p0[i], q[i], radius, stiffness, weight,
                                  u_floor, u_horizon, peak_max_iter, utol, slope_jac, 0)
        # t_peak = t0 − g′/g″ (one Newton step: the implicit-function gradient of
        # t_peak) where the maximum is interior, else t0 held (no gradient).
        interior = (t0 > end_factor * math.exp(u_floor)
                    and t0 < math.exp(u_horizon) / end_factor and d2 < 0)
        t_peak = t0 - d1 / d2 if interior else t0
        for j in range(5):
            dtp[j] = -(slope_jac[0, j, 0] / d2 - d1 * slope_jac[1, j, 0] / (d2 * d2)) \
                if interior else 0.0
        delta = smooth_rel * t_peak
        if stick_row:
            excess = t_root[i] - t_peak
            r = excess / delta
            a = math.sqrt(-_expm1(-r * r)) if excess > 0 else 0.0
            if a > 0:  # (a = 0 also where r² underflows: the root is t_peak to rounding)
                e = math.exp(-r * r)
                t_out[i] = t_peak + excess * a
                for j in range(5):
                    dd = jac_root[j, i] - dtp[j]
                    dr = (dd - r * smooth_rel * dtp[j]) / delta
                    jac[j, i] = dtp[j] + dd * a + excess * (r * e / a) * dr
            else:
                t_out[i] = t_peak
                for j in range(5):
                    jac[j, i] = dtp[j]
            continue
        # no root (STEADY): t = t_peak exp(x), x = clip(2G/(c δ t_peak), −saturate_at, 0)
        gap, g1 = _gap_partials(t_peak, v[i], fmin[i], h[i], p0[i], q[i], radius, weight,
                               stiffness, partial)
        c_raw = -(d2 + d3 * (t_peak - t0))
        scale_raw = _maximum(c_raw, 0.0) * delta * t_peak
        scale = scale_raw if scale_raw > 1e-300 else 1e-300
        y = 2.0 * gap / scale
        x = _minimum(_maximum(y, -saturate_at), 0.0)
        em1 = _expm1(x)
        t_out[i] = t_peak + t_peak * em1
        for j in range(5):
            dgap = partial[j] + g1 * dtp[j]
            dc = -(slope_jac[1, j, 0] + d3 * dtp[j]) if c_raw > 0 else 0.0
            dscale = smooth_rel * (dc * t_peak * t_peak + 2.0 * c_raw * t_peak * dtp[j]) \
                if scale_raw > 1e-300 else 0.0
            dx = (2.0 * dgap / scale - 2.0 * gap * dscale / (scale * scale)) \
                if -saturate_at < y < 0 else 0.0
            jac[j, i] = dtp[j] * (1.0 + em1) + t_peak * (1.0 + em1) * dx
    return t_out, regime, jac



#: The functions of this module the entry points run, compiled as copies of the same
#: code (:func:`compiled_loops`).
KERNELS = ("_where", "_absolute", "_maximum", "_minimum", "_log", "_exp", "_expm1", "_log_exprel",
           "_dlog_exprel", "_d2log_exprel", "_d3log_exprel", "_column_strength",
           "_column_partials", "_column_start", "_slider_strength", "_slider_partials",
           "_slider_start", "_strength_of", "_partials_of", "_start_of", "_newton", "_rows",
           "stick", "slider", "_phi", "_slopes", "_falling", "_illinois", "_peak_row", "peak",
           "_gap_partials",
           "peak_gap", "_margin_slope", "margin", "continued")

#: The formulas of other modules the loops call: compiled as they are, in their modules.
FORMULAS = {"log_exprel_formula": log_exprel_formula,
            "dlog_exprel_formula": dlog_exprel_formula,
            "d2log_exprel_formula": d2log_exprel_formula,
            "d3log_exprel_formula": d3log_exprel_formula,
            "aging_exponent_of_product": aging_exponent_of_product}


def interpreted_loops() -> Loops:
    """The loops run by the Python interpreter (the reference; no compilation)."""
    return Loops(stick, peak, slider, continued, peak_gap, margin)


def compiled_loops(njit, *, cache) -> Loops:
    """The same loops compiled by ``njit`` (``numba.njit``); the entry points with
    ``cache=cache`` (Numba's on-disk cache).

    Each function of :data:`KERNELS` is compiled as a copy of its own code object
    whose globals are this module's with every kernel and formula replaced by its
    compiled dispatcher, so that a compiled loop calls compiled loops where the
    interpreted one calls interpreted ones: one source, two runners. The copies keep
    their module, name and file, so Numba's cache keys them as module-level functions
    (no closure, no cells: the key is their bytecode and this file's stamp).
    """
    namespace = dict(globals())
    for name, formula in FORMULAS.items():
        namespace[name] = njit(formula)
    for name in KERNELS:
        function = globals()[name]
        copy = types.FunctionType(function.__code__, namespace, function.__name__,
                                  function.__defaults__)
        copy.__doc__ = function.__doc__
        namespace[name] = njit(copy, cache=cache and name in Loops._fields)
    return Loops(*(namespace[name] for name in Loops._fields))


_LOOPS: list = []


def loops(*, compiled=True) -> Loops:
    """The compiled loops (built once per process), or the interpreted ones.

    Falls back to the interpreted loops, once and for the whole process, if
    Numba cannot compile them. The compiled entry points are loaded from Numba's
    on-disk cache where it holds them (:func:`.kernel_cache.use_cache_directory`),
    else compiled and stored there.
    """
    if not compiled:
        return interpreted_loops()
    if not _LOOPS:
        try:
            # NUMBA_CACHE_DIR before Numba reads its configuration
            directory = use_cache_directory()
            # Imported here, not at the top: numba costs ~0.5 s of import (measured with
            # `python -c "import numba"`) that `import janssen.models` need not pay.
            import numba
            from numba.core.config import reload_config

            if directory is not None and numba.config.CACHE_DIR != directory:
                # Numba was imported before the variable was set: read the environment
                # again, as Numba's compiler does before every compile
                reload_config()
            # Never the in-tree fallback (a __pycache__ beside this file): no cache
            # unless Numba's cache is the directory chosen
            cache = directory is not None and numba.config.CACHE_DIR == directory
            built = compiled_loops(numba.njit, cache=cache)
            one = np.ones(1)
            for rows_of_law in (built.stick, built.slider):  # compile (or load) now
                rows_of_law(one, one, one, one, one, one, 1.0, 1.0, 1.0, 1, 1e-13)
            built.peak(one, one, one, one, 1.0, 1.0, 1.0, -1.0, 1.0, 1, 1e-12)
            built.peak_gap(one, one, one, one, one, 1.0, 1.0, 1.0, -1.0, 1.0, 1, 1e-12)
            built.margin(one, one, one, one, one, 1.0, 1.0, 1.0, -1.0, 1.0, 1, 1e-12)
            built.continued(one, one, one, one, one, 1.0, 1.0, 1.0, 1.0, 1, 1e-13, -1.0, 1.0,
                            1, 1e-12, 10.0, 0.1, 40.0, 8.0)
        except Exception:  # no working Numba: the same loops, interpreted
            built = interpreted_loops()
        _LOOPS.append(built)
    return _LOOPS[0]
