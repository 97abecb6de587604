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

The same equations hold for a single slider on a spring (a paper-on-paper
slider, Heslot et al. 1994) with the Janssen strength replaced by
``S(t) = F_N µs(t)``: :func:`slider_strength`, :func:`slider_stick_gap`,
:func:`solve_slider_stick_time`. Its ``g`` is concave for every ``βs ≥ 0``
(``S`` grows as ``log t``), the spring stiffness ``k`` and the normal load
``F_N`` are per row (real records come from different springs), and the
same Newton loop solves it (:mod:`.stick_loops` ``_newton``). Its root
also has a closed form, ``t = −(c/kV) W₋₁(−(kV/c) e^{−A/c})`` with ``c =
F_N βs / ln 10`` and ``A = F_N µs0 − F_min`` (Lambert W, lower branch), which
the tests use as an independent reference; the maximum of ``g`` is at
``t = c/(kV)`` (:func:`slider_peak_gap`, closed form, no Op needed).

Layers, one module each:

- here: the physics (:func:`strength`, :func:`stick_gap`, on NumPy and
  PyTensor alike) and the array API :func:`solve_stick_time` /
  :func:`solve_peak_gap` (broadcasting, input checks, typed results);
- :mod:`.stick_loops`: the Newton and Illinois iterations, written once as
  scalar loops that run compiled by Numba or interpreted (one convergence
  rule);
- :mod:`.stick_ops`: ``stick_time_tensor``, ``peak_tensor`` and the rest, the
  PyTensor Ops whose gradients are the implicit-function theorem
  ``dt/dθ = −(∂g/∂θ)/(∂g/∂t)`` (in closed form from the loops) and the envelope
  theorem (on the symbolic :func:`stick_gap`), and their nopython implementation
  for PyTensor's Numba backend (``janssen.models`` exports the tensor functions);
- :mod:`.kernel_cache`: where Numba's own cache keeps the compiled loops (a folder
  named after their source, under the user cache).
"""

import math
from enum import IntEnum
from typing import NamedTuple

import numpy as np

from .backend import namespace
from .constants import PAPER, Constants
from .friction import aging_exponent_of_product, mu_static_aged
from .janssen import janssen_argument, log_janssen_force
from .special import dlog_exprel
from .stick_loops import loops

__all__ = [
    "Regime",
    "StickSolution",
    "HORIZON_S",
    "strength",
    "stick_gap",
    "solve_stick_time",
    "solve_peak_gap",
    "stick_rows",
    "peak_rows",
    "peak_slope_rows",
    "MAX_ITER",
    "RTOL",
    "PEAK_MAX_ITER",
    "PEAK_UTOL",
    "PEAK_FLOOR_S",
    "FAST_SOLVERS",
    "slider_strength",
    "slider_log_strength",
    "slider_log_jacobian",
    "slider_stick_gap",
    "slider_rows",
    "solve_slider_stick_time",
    "slider_peak_gap",
    "SMOOTH_REL",
    "SATURATE_AT",
    "continued_stick_time",
    "slider_peak_curvature",
    "PEAK_END_FACTOR",
    "FAR_EXCESS",
    "continued_rows",
    "peak_gap_rows",
    "continued_by_regime",
    "slider_continued_rows",
    "log_strength",
    "column_log_jacobian",
    "JACOBIAN_FLOOR",
    "margin_rows",
    "solve_strength_margin",
]

#: Longest stick time the solver looks for [s] (~30 000 years).
HORIZON_S = 1e12
#: Newton iterations at most (a double root at tangency converges linearly).
MAX_ITER = 200
#: Relative tolerance on the stick time.
RTOL = 1e-13
#: Regula-falsi (Illinois) iterations at most for the maximum of g over log t.
PEAK_MAX_ITER = 100
#: Tolerance on ``u = ln t_peak`` (φ has slope ≈ −1, so also on φ).
PEAK_UTOL = 1e-12
#: Shortest time searched for the maximum of g [s].
PEAK_FLOOR_S = 1e-12
#: Width of the smooth continuation through the transition, as a fraction of ``t_peak``
#: (:func:`continued_stick_time`): it bounds ``|dt/dθ|`` at the tangency to about
#: ``1/SMOOTH_REL`` times its value far from it and moves ``t`` there by at most
#: ``0.27 SMOOTH_REL t_peak``, and not at all (to rounding) where the root lies more
#: than ``6 SMOOTH_REL t_peak`` beyond the peak.
SMOOTH_REL = 0.1
#: The continuation past the tangency, ``t_peak exp(x)``, is held at ``x = −SATURATE_AT``
#: below it (``t ≈ 4·10⁻¹⁸ t_peak``: ``F_max = F_min`` to rounding).
SATURATE_AT = 40.0
#: ``t_peak`` within this factor of the search interval's ends is taken as held there
#: (``g′ ≠ 0``): no Newton correction of it, no gradient.
PEAK_END_FACTOR = 10.0
#: A root more than this many widths ``δ = SMOOTH_REL · t_peak`` beyond the peak is its
#: own continuation (``exp(−FAR_EXCESS²) ≈ 1.6e-28`` below rounding): the fused loop
#: (:func:`continued_rows`) then skips the search for the peak.
FAR_EXCESS = 8.0
#: ``dε/d log F_max`` below which the column likelihood continues ``log J`` by its Taylor
#: expansion (:func:`column_log_jacobian`): the wall at a cycle's tangency made smooth.
JACOBIAN_FLOOR = 1e-2
#: Use the compiled loops (:mod:`.stick_loops`); False runs the same loops interpreted.
FAST_SOLVERS = True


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


def _rows(*arrays):
    """Broadcast ``arrays`` to one shape; return it and the flat contiguous float copies."""
    arrays = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in arrays))
    return arrays[0].shape, [np.ascontiguousarray(a).reshape(-1) for a in arrays]


def stick_rows(v, fmin, h, p0, q, constants: Constants = PAPER, *, compiled=None,
               jacobian=False):
    """Stick time and regime of each row by the loop of :mod:`.stick_loops`.

    Unchecked inputs (:func:`solve_stick_time` checks): a row with a non-finite
    input or ``q < 0`` is ``NEVER_SLIPS``. Returns ``(t, regime)`` of the
    broadcast shape, ``t = 0`` where there is no slip, and with ``jacobian`` also
    ``jac`` (shape ``(5,) + shape``): ``jac[j]`` is ``dt/d(input j)`` of ``(V,
    F_min, H, p_s0, q_s)`` by the implicit-function theorem (0 without a slip).

    ``compiled`` selects the Numba-compiled loop (True), the interpreted one
    (False) or :data:`FAST_SOLVERS` (None); both run the same source.
    """
    shape, flat = _rows(v, fmin, h, p0, q)
    c = constants
    stick = loops(compiled=FAST_SOLVERS if compiled is None else compiled).stick
    t, regime, jac = stick(*flat, np.full(flat[0].size, c.stiffness_N_m), c.radius_m,
                           c.weight_per_height_N_m, HORIZON_S, MAX_ITER, RTOL)
    out = t.reshape(shape), regime.reshape(shape)
    return (*out, jac[:5].reshape((5,) + shape)) if jacobian else out


def peak_rows(v, h, p0, q, constants: Constants = PAPER, *, compiled=None):
    """Time of the maximum of ``g`` [s] for each row (``q ≥ 0``), see :func:`stick_rows`."""
    return peak_slope_rows(v, h, p0, q, constants, compiled=compiled)[0]


def peak_slope_rows(v, h, p0, q, constants: Constants = PAPER, *, compiled=None):
    """``t_peak`` of each row and the slopes ``g′``, ``g″``, ``g‴`` of the column law there.

    ``t_peak`` [s] is searched with ``max(q, 0)``; ``g′(t_peak)`` [N/s],
    ``g″(t_peak)`` [N/s²] and ``g‴(t_peak)`` [N/s³] are evaluated with ``q`` as
    given. Returns ``(t_peak, d1, d2, d3, jac)``: ``jac[0, i]`` and ``jac[1, i]``
    (shape ``(2, 5) + shape``) are
    the partial derivatives of ``g′`` and ``g″`` at the fixed ``t_peak`` with
    respect to input ``i`` of ``(V, F_min, H, p_s0, q_s)`` (what :mod:`.stick_ops`
    needs for the implicit-function gradient of ``t_peak``; no symbolic
    second and third derivatives in the graph).
    """
    shape, flat = _rows(v, h, p0, q)
    c = constants
    peak = loops(compiled=FAST_SOLVERS if compiled is None else compiled).peak
    t, d1, d2, d3, jac = peak(*flat, c.radius_m, c.stiffness_N_m, c.weight_per_height_N_m,
                              math.log(PEAK_FLOOR_S), math.log(HORIZON_S), PEAK_MAX_ITER,
                              PEAK_UTOL)
    return (t.reshape(shape), d1.reshape(shape), d2.reshape(shape), d3.reshape(shape),
            jac.reshape((2, 5) + shape))


def continued_rows(v, fmin, h, p0, q, constants: Constants = PAPER, *, compiled=None):
    """Stick time continued through the transition, and its gradient, by one loop.

    The value is :func:`continued_stick_time` of the larger root, ``t_peak``
    (corrected by one Newton step where it is interior), ``G = g(t_peak)`` and ``c =
    −g″(t_peak)``, as :func:`.stick_ops.continued_stick_time_tensor` composes them;
    the loop of :mod:`.stick_loops` evaluates it and its derivatives by the chain rule
    in closed form, and skips the search for the peak on rows whose root lies more
    than :data:`FAR_EXCESS` widths beyond it (where the continuation is the root).

    Returns
    -------
    t, regime, jac : ndarray
        ``t`` [s] (0 on ``NEVER_SLIPS`` rows), the :class:`Regime` of each row, and
        ``jac`` (shape ``(5,) + shape``): ``dt/d`` each of ``(V, F_min, H, p_s0, q_s)``.
    """
    shape, flat = _rows(v, fmin, h, p0, q)
    c = constants
    fused = loops(compiled=FAST_SOLVERS if compiled is None else compiled).continued
    t, regime, jac = fused(*flat, c.radius_m, c.stiffness_N_m, c.weight_per_height_N_m,
                           HORIZON_S, MAX_ITER, RTOL, math.log(PEAK_FLOOR_S),
                           math.log(HORIZON_S), PEAK_MAX_ITER, PEAK_UTOL, PEAK_END_FACTOR,
                           SMOOTH_REL, SATURATE_AT, FAR_EXCESS)
    return t.reshape(shape), regime.reshape(shape), jac.reshape((5,) + shape)


def peak_gap_rows(v, fmin, h, p0, q, constants: Constants = PAPER, *, compiled=None):
    """``G = max_t g(t)`` [N] of each row and ``∂g/∂θ`` at the fixed ``t_peak`` (the
    envelope theorem's gradient), for ``θ = (V, F_min, H, p_s0, q_s)``: ``(G, jac)``,
    ``jac`` of shape ``(5,) + shape``. ``t_peak`` as :func:`peak_rows` finds it."""
    return _envelope_rows("peak_gap", v, fmin, h, p0, q, constants, compiled)


def _envelope_rows(kind, v, fmin, h, p0, q, constants, compiled):
    """A per-row extremum over ``t`` of the column law and its envelope-theorem gradient
    in ``(V, F_min, H, p_s0, q_s)``, from the loop ``kind`` (``peak_gap`` or ``margin``)
    of :mod:`.stick_loops`: ``(value, jac)``, ``jac`` of shape ``(5,) + shape``."""
    shape, flat = _rows(v, fmin, h, p0, q)
    c = constants
    rows = getattr(loops(compiled=FAST_SOLVERS if compiled is None else compiled), kind)
    value, jac = rows(*flat, c.radius_m, c.stiffness_N_m, c.weight_per_height_N_m,
                      math.log(PEAK_FLOOR_S), math.log(HORIZON_S), PEAK_MAX_ITER, PEAK_UTOL)
    return value.reshape(shape), jac.reshape((5,) + shape)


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
        rounding noise of ``g`` where that is larger (the rule of
        :mod:`.stick_loops`).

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
    t, regime = stick_rows(v, fmin, h, p0, q, constants)
    t_stick = np.where(regime == Regime.STICK_SLIP, t, np.nan)
    load_rate = constants.stiffness_N_m * v * 1e-6
    return StickSolution(t_stick, fmin + load_rate * t_stick, regime)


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
    (:mod:`.stick_loops`; Dowell & Jarratt, BIT 11, 168 (1971)). Where ``φ``
    keeps one sign over the whole bracket the maximum is at that end.

    Returns
    -------
    t_peak_s, gap_N : ndarray
        Time of the maximum [s] (clipped to the search interval) and
        ``g(t_peak)`` [N].
    """
    v, fmin, h, p0, q = (np.asarray(a, dtype=float) for a in np.broadcast_arrays(
        velocity_um_s, force_min_N, height_m, p_s0, q_s))
    t_peak = peak_rows(v, h, p0, q, constants)
    with np.errstate(over="ignore"):
        gap = stick_gap(t_peak, velocity_um_s=v, force_min_N=fmin, height_m=h,
                        p_s0=p0, q_s=q, constants=constants)
    return t_peak, gap


# ---------------------------------------------------------------------------
# the column's strength scatter: S(t) e^ε, ε ~ Normal(0, σ) per cycle
# ---------------------------------------------------------------------------


def log_strength(t_s, *, height_m, p_s0, q_s, constants: Constants = PAPER):
    """``log S(t)``, the log strength of a column stuck ``t`` seconds (eq. 1 with
    ``K µs(t) = p_s0 + q_s log10 t``): the centre of its strength scatter."""
    xp = namespace(t_s, height_m, p_s0, q_s)
    return log_janssen_force(height_m, p=p_s0 + q_s * xp.log10(t_s), direction=1,
                             constants=constants)


def column_log_jacobian(t_s, force_ratio, *, height_m, p_s0, q_s,
                        constants: Constants = PAPER, floor=0.0):
    """``log(dε / d log F_max)`` of a column's cycle: the strength scatter's change of variables.

    A cycle's strength is ``S(t) e^ε`` and it slips where the load ``F_min + kVt``
    reaches it (the larger root of ``g``, eqs. 2–3). Given ``F_max`` and the loading's
    start ``F_min``, ``t = (F_max − F_min)/(kV)`` and ``ε = log F_max − log S(t)`` are
    explicit, and the density of ``log F_max`` is that of ``ε`` times::

        J = dε/dlog F_max = 1 − α_D(t) · F_max / (F_max − F_min),
        α_D(t) = d ln S / d ln t = α · D(x),  α = 2 log10(e) H q_s / R,

    ``D = d log exprel/dx`` at ``x = 2 H (p_s0 + q_s log10 t)/R`` (``α_D → α``, the
    tall-column exponent, for ``x ≫ 1``). ``J > 0`` exactly where the load crosses the
    strength from below at ``t`` (the slip root); elsewhere no cycle slips at that
    ``F_max`` and the density is 0. (``J`` is 0.87, 0.72 and 0.17 at 5 nm/s, 1 µm/s and
    4.3 µm/s for the bundled parameters; a cycle at its tangency has ``J → 0``.)

    With ``floor = 0`` this is ``log J``, −∞ where ``J ≤ 0``. With ``floor = J₀ > 0``
    (:data:`JACOBIAN_FLOOR` in the likelihood) ``log J`` is continued below ``J₀`` by
    its second-order Taylor expansion at ``J₀``, ``log J₀ + u − u²/2`` with ``u = (J −
    J₀)/J₀``: finite, C², and falling quadratically past the slip branch. The exact
    density vanishes linearly at ``J = 0``, a wall in the parameters wherever an
    observed ``F_max`` is near its tangency; a leapfrog step across it met ``−∞`` (68
    divergences in 2000 draws, at target acceptance 0.95, on a simulated transition
    file whose 4.25 µm/s row has
    ``J ≈ 0.04``). The continuation moves probability only within ``J < J₀`` of some
    row, where the exact density is below ``J₀`` times its value at ``J = 1``; on that
    file ``J₀ = 10⁻³`` still left 33 divergences (a step far past the branch costs
    ``u²/2``), ``10⁻²`` none, with the row's posterior median ``J`` unchanged (0.043).

    Parameters
    ----------
    t_s : array_like or TensorVariable
        Stick time ``(F_max − F_min)/(kV)`` [s], positive.
    force_ratio : array_like or TensorVariable
        ``F_max / (F_max − F_min)`` [-], above 1.
    height_m, p_s0, q_s : array_like or TensorVariable
        ``H`` [m], ``K µs0`` and ``K βs ≥ 0`` [-].
    constants : Constants
        The column radius.
    floor : float
        ``J₀`` of the continuation (0: none, the exact ``log J``).

    Returns
    -------
    array or TensorVariable
        The log Jacobian [-], ≤ 0.
    """
    xp = namespace(t_s, force_ratio, height_m, p_s0, q_s)
    x = janssen_argument(height_m, p=p_s0 + q_s * xp.log10(t_s), constants=constants)
    jac = 1.0 - aging_exponent_of_product(height_m, q_s, constants.radius_m) * \
        dlog_exprel(x) * force_ratio
    edge = max(float(floor), 0.0)
    above = jac > edge if edge > 0 else jac > 0
    # the log of a value clipped into its domain on the other branch, so that neither
    # branch's value nor its gradient is NaN (a NaN gradient survives a where)
    exact = xp.log(xp.where(above, jac, 1.0))
    if edge == 0:
        return xp.where(above, exact, -np.inf)
    u = (jac - edge) / edge
    return xp.where(above, exact, math.log(edge) + u - 0.5 * u * u)


def margin_rows(v, fmin, h, p0, q, constants: Constants = PAPER, *, compiled=None):
    """``ε_min = min_t [log(F_min + kVt) − log S(t)]`` of each row, and its gradient.

    The threshold of sticking under the strength scatter: the strength ``S(t) e^ε``
    catches the load ``F_min + kVt`` at some ``t`` exactly when ``ε ≥ ε_min`` (the
    tangency), so a row slides steadily with probability ``Φ(ε_min / σ)`` for ``ε ~
    Normal(0, σ)``. The minimiser solves ``kVt/(F_min + kVt) = α_D(t)`` (``α_D = d ln
    S/d ln t``); its left side rises as ``r(1 − r)`` in ``ln t`` and ``α_D`` as at most
    ``α²/12``, so for ``α < 12/13`` the root is unique; ``q = 0`` (no aging) puts the
    minimum at :data:`PEAK_FLOOR_S`, and a strength that outgrows the load to the
    horizon (``α ≥ 1``) at :data:`HORIZON_S`. Unchecked inputs (``F_min > 0``), the
    loop of :mod:`.stick_loops`.

    Returns
    -------
    eps_min, jac : ndarray
        ``ε_min`` [-] and ``jac`` (shape ``(5,) + shape``), ``∂ε_min/∂`` each of ``(V,
        F_min, H, p_s0, q_s)`` at the fixed minimiser (the envelope theorem).
    """
    return _envelope_rows("margin", v, fmin, h, p0, q, constants, compiled)


def solve_strength_margin(*, velocity_um_s, force_min_N, height_m, p_s0, q_s,
                          constants: Constants = PAPER):
    """``ε_min`` of each row (:func:`margin_rows`), with its inputs checked.

    Raises
    ------
    ValueError
        If an input is not finite, ``F_min ≤ 0`` or ``q_s < 0``.
    """
    v, fmin, h, p0, q = (np.asarray(a, dtype=float) for a in np.broadcast_arrays(
        velocity_um_s, force_min_N, height_m, p_s0, q_s))
    if not all(np.all(np.isfinite(a)) for a in (v, fmin, h, p0, q)):
        raise ValueError("solve_strength_margin: inputs must be finite")
    if np.any(fmin <= 0) or np.any(q < 0):
        raise ValueError("solve_strength_margin: F_min must be positive and q_s = K·βs "
                         "non-negative")
    return margin_rows(v, fmin, h, p0, q, constants)[0]


# ---------------------------------------------------------------------------
# a slider on a spring: strength F_N µs(t)
# ---------------------------------------------------------------------------


def slider_strength(t_s, *, normal_load_N, mu_s0, beta_s):
    """Strength of a slider after sticking ``t`` seconds, ``F_N (µs0 + βs log10 t)`` [N].

    Parameters
    ----------
    t_s : array_like or TensorVariable
        Time at rest [s], positive.
    normal_load_N : array_like or TensorVariable
        Normal load ``F_N`` [N].
    mu_s0, beta_s : array_like or TensorVariable
        ``µs`` at 1 s and the aging rate per decade [-].
    """
    return normal_load_N * mu_static_aged(t_s, mu_s0=mu_s0, beta_s=beta_s)


def slider_log_strength(t_s, *, normal_load_N, mu_s0, beta_s):
    """``log(F_N µs(t))``, the log strength of a slider stuck ``t`` seconds.

    The centre of the slider's strength scatter (:func:`slider_log_jacobian`
    says why it is taken at the observed stick time). Where ``µs(t) ≤ 0`` (a
    draw far out: βs large against µs0) the strength is not physical; its log
    is then that of ``F_N`` alone, finite, and :func:`slider_log_jacobian` is
    −∞ there, which excludes such parameters.

    Parameters
    ----------
    t_s, normal_load_N, mu_s0, beta_s : array_like or TensorVariable
        As :func:`slider_strength`.
    """
    xp = namespace(t_s, normal_load_N, mu_s0, beta_s)
    mu = mu_static_aged(t_s, mu_s0=mu_s0, beta_s=beta_s)
    return xp.log(normal_load_N) + xp.log(xp.where(mu > 0, mu, 1.0))


def slider_log_jacobian(t_s, force_ratio, *, mu_s0, beta_s):
    """``log(dε / d log F_max)`` of a slider's cycle: the strength scatter's change of variables.

    The slider's likelihood puts the cycle-to-cycle scatter on the strength:
    a cycle's strength is ``F_N µs(t) e^ε`` and the slip happens where the load
    ``F_min + kVt`` reaches it (the larger root of ``g``, eqs. 2–3). Given the
    observed ``F_max`` and ``F_min``, the stick time ``t = (F_max − F_min)/(kV)``
    and ``ε = log F_max − log(F_N µs(t))`` are explicit, so no root is solved (the
    root's slope in µs0 near the tangency, ~31 s per unit µs0 over 1e-4, is what
    kept NUTS from mixing on the real k = 168 record when the scatter was put on
    ``F_max``). The density of ``log F_max`` is that of ``ε`` times::

        dε/dlog F_max = 1 − βs F_max / (ln 10 · µs(t) · (F_max − F_min))

    positive exactly when the load crosses the strength from below at ``t``
    (``g`` falls through zero: the slip root). Where it is not (or ``µs(t) ≤ 0``)
    no cycle slips at that ``F_max``: −∞.

    Parameters
    ----------
    t_s : array_like or TensorVariable
        Observed stick time ``(F_max − F_min)/(kV)`` [s], positive.
    force_ratio : array_like or TensorVariable
        ``F_max / (F_max − F_min)`` [-], above 1.
    mu_s0, beta_s : array_like or TensorVariable
        ``µs`` at 1 s and the aging rate per decade [-], ``βs ≥ 0``.

    Returns
    -------
    array or TensorVariable
        The log Jacobian [-], ≤ 0; −∞ outside the slip branch.
    """
    xp = namespace(t_s, force_ratio, mu_s0, beta_s)
    mu = mu_static_aged(t_s, mu_s0=mu_s0, beta_s=beta_s)
    x = beta_s * force_ratio / (math.log(10) * xp.where(mu > 0, mu, 1.0))
    slips = (mu > 0) & (x < 1)
    # the log of a value clipped into its domain on the other branch, so that neither
    # branch's value nor its gradient is NaN (a NaN gradient survives a where)
    return xp.where(slips, xp.log1p(-xp.where(slips, x, 0.0)), -np.inf)


def slider_stick_gap(t_s, *, velocity_um_s, force_min_N, stiffness_N_m, normal_load_N,
                     mu_s0, beta_s):
    """``g(t) = F_N µs(t) − F_min − k V t`` [N] of a slider; the slip is its larger root.

    Same equations as :func:`stick_gap` (eqs. 2–3) with the slider's strength;
    ``stiffness_N_m`` is the spring's ``k`` [N/m], per row.
    """
    load_rate = stiffness_N_m * velocity_um_s * 1e-6
    return slider_strength(t_s, normal_load_N=normal_load_N, mu_s0=mu_s0, beta_s=beta_s) - (
        force_min_N + load_rate * t_s)


def slider_rows(v, fmin, normal_load, mu0, beta, stiffness, *, compiled=None,
                jacobian=False):
    """Stick time and regime of each slider row by the loop of :mod:`.stick_loops`.

    Unchecked inputs (:func:`solve_slider_stick_time` checks; a non-finite row
    or ``βs < 0`` is ``NEVER_SLIPS``). Returns ``(t, regime)`` of the broadcast
    shape, ``t = 0`` where there is no slip, and with ``jacobian`` also ``jac``
    (shape ``(6,) + shape``, ``dt/d`` each of ``(V, F_min, F_N, µs0, βs, k)``).
    """
    shape, flat = _rows(v, fmin, normal_load, mu0, beta, stiffness)
    slider = loops(compiled=FAST_SOLVERS if compiled is None else compiled).slider
    t, regime, jac = slider(*flat, 1.0, 1.0, HORIZON_S, MAX_ITER, RTOL)
    out = t.reshape(shape), regime.reshape(shape)
    return (*out, jac.reshape((6,) + shape)) if jacobian else out


def solve_slider_stick_time(*, velocity_um_s, force_min_N, stiffness_N_m, normal_load_N,
                            mu_s0, beta_s) -> StickSolution:
    """Stick time and ``F_max`` of a slider's stick-slip cycle, vectorised over rows.

    Parameters
    ----------
    velocity_um_s : array_like
        Driving velocity ``V`` [µm/s], positive.
    force_min_N : array_like
        Spring force after the slip ``F_min`` [N].
    stiffness_N_m : array_like
        Spring stiffness ``k`` [N/m], positive.
    normal_load_N : array_like
        Normal load ``F_N`` [N], positive.
    mu_s0 : array_like
        Static friction coefficient at ``t = 1 s`` [-].
    beta_s : array_like
        Aging rate per decade of ``t`` [-], non-negative.

    Returns
    -------
    StickSolution
        As :func:`solve_stick_time`: ``STEADY`` where ``F_N µs(t)`` never
        catches ``F_min + kVt``, ``NEVER_SLIPS`` where the root lies beyond
        :data:`HORIZON_S`.

    Raises
    ------
    ValueError
        If ``beta_s < 0``, an input is not finite, or ``k`` or ``F_N`` is not positive.
    """
    arrays = [np.asarray(a, dtype=float) for a in np.broadcast_arrays(
        velocity_um_s, force_min_N, normal_load_N, mu_s0, beta_s, stiffness_N_m)]
    v, fmin, fn, mu0, beta, k = arrays
    if not all(np.all(np.isfinite(a)) for a in arrays):
        raise ValueError("solve_slider_stick_time: inputs must be finite")
    if np.any(beta < 0):
        raise ValueError("solve_slider_stick_time: beta_s must be non-negative")
    if np.any(k <= 0) or np.any(fn <= 0) or np.any(v <= 0):
        raise ValueError("solve_slider_stick_time: stiffness, normal load and velocity "
                         "must be positive")
    t, regime = slider_rows(v, fmin, fn, mu0, beta, k)
    t_stick = np.where(regime == Regime.STICK_SLIP, t, np.nan)
    return StickSolution(t_stick, fmin + k * v * 1e-6 * t_stick, regime)


def slider_peak_gap(*, velocity_um_s, force_min_N, stiffness_N_m, normal_load_N, mu_s0,
                    beta_s):
    """Time and value of the maximum of a slider's ``g(t)`` [s], [N], in closed form.

    ``g′(t) = F_N βs / (t ln 10) − kV`` vanishes at ``t_peak = F_N βs / (kV ln 10)``;
    ``max g < 0`` is steady sliding. ``t_peak`` is held at least
    :data:`PEAK_FLOOR_S` (``βs = 0`` puts the maximum at ``t → 0``, where ``g → F_N
    µs0 − F_min`` up to the floor's ``log10``). NumPy or PyTensor, broadcasting; the
    gradient of ``g(t_peak)`` is the envelope theorem's with ``t_peak`` differentiated
    too, which is exact since ``g′(t_peak) = 0``.
    """
    xp = namespace(velocity_um_s, force_min_N, stiffness_N_m, normal_load_N, mu_s0, beta_s)
    rate = stiffness_N_m * velocity_um_s * 1e-6
    t_peak = xp.maximum(normal_load_N * beta_s / (rate * math.log(10.0)), PEAK_FLOOR_S)
    gap = slider_stick_gap(t_peak, velocity_um_s=velocity_um_s, force_min_N=force_min_N,
                           stiffness_N_m=stiffness_N_m, normal_load_N=normal_load_N,
                           mu_s0=mu_s0, beta_s=beta_s)
    return t_peak, gap


# ---------------------------------------------------------------------------
# a likelihood continuous through the transition (both strength laws)
# ---------------------------------------------------------------------------


def continued_stick_time(*, t_root_s, stick, t_peak_s, gap_N, curvature_N_s2,
                         smooth_rel=SMOOTH_REL):
    """Stick time continued smoothly through the stick-slip/steady transition [s].

    The exact stick time is ``t = t_peak + D`` with ``D ≥ 0`` the distance of the
    larger root from the maximum of ``g``. Near the tangency ``D ≈ √(2G/c)``
    (``G = max g``, ``c = −g″(t_peak)``): ``F_max(θ)`` has an infinite slope where
    the two roots merge, and past it (``G < 0``) there is no root at all. A sampler
    that steps onto a row at its tangency gets an unbounded gradient (the
    divergences of the slider fit), and one that steps past it a jump (``F_max``
    from ``F_c`` to ``F_min``). This function is a smooth continuation of the model
    through that point, not physics: with ``u = D²`` on rows with a root and ``u =
    2G/c`` (the same to first order, and negative past the tangency) on rows
    without one, and ``δ = smooth_rel · t_peak``,

        t = t_peak + √(u (1 − exp(−u/δ²)))     (u ≥ 0)
        t = t_peak exp(u/(δ t_peak))           (u < 0)

    which is C¹ in ``θ`` through the transition (slope ``1/δ`` in ``u`` on both
    sides of ``u = 0``), has ``|dt/du| ≤ 1/δ``, and differs from the exact root by
    at most ``0.27 δ``, by ``D exp(−D²/δ²)/2`` away from the tangency (exact to
    rounding once ``D > 6δ``). Past the
    tangency ``t`` falls from ``t_peak`` to 0 (``F_max → F_min``, the old no-slip
    value) within ``|G| ~ smooth_rel · c t_peak²``: a stick-slip row the parameters
    put past the transition is penalised, as it must be. A continuation that stays
    near ``t_peak`` instead (``t_peak + δ tanh``, tried first) let the k = 168
    record fit with every row past its tangency (``βs ≈ 0.16``, ``F_max ≈ F_min +
    F_N βs/ln 10``): a spurious mode of the continuation, not of the physics.

    Parameters
    ----------
    t_root_s : array_like or TensorVariable
        Larger root of ``g`` [s] where ``stick`` (any finite value elsewhere).
    stick : array_like of bool or TensorVariable
        Rows where the root exists.
    t_peak_s, gap_N, curvature_N_s2 : array_like or TensorVariable
        ``t_peak`` [s], ``G = g(t_peak)`` [N] and ``c = −g″(t_peak)`` [N/s²].
    smooth_rel : float
        ``δ / t_peak`` (:data:`SMOOTH_REL`).
    """
    xp = namespace(t_root_s, t_peak_s, gap_N, curvature_N_s2)
    delta = smooth_rel * t_peak_s
    excess = xp.maximum(xp.where(stick, t_root_s - t_peak_s, 0.0), 0.0)
    # u/δ² on each side, computed apart so that neither branch sees the other's
    # argument (no NaN through a switch into a gradient); the curvature is guarded
    # where it vanishes (βs = 0 puts t_peak at the floor with g″ = 0).
    c_scale = xp.maximum(curvature_N_s2 * delta * t_peak_s, 1e-300)
    x_no_root = xp.maximum(xp.minimum(2.0 * gap_N / c_scale, 0.0), -SATURATE_AT)
    x_no_root = xp.where(stick, 0.0, x_no_root)
    # D·√(1 − exp(−D²/δ²)): slope 1/δ in u = D² at the tangency, and the exact root
    # to within D·exp(−D²/δ²)/2 away from it (a rational form u/√(u + δ²) was off
    # by δ²/2D, 0.25 % of t at D = t_peak: a bias of 3.6 sd in K·µs0 from a
    # precise record). The square root is evaluated at a safe argument where
    # D = 0, so that no 0·∞ reaches a gradient.
    has_excess = excess > 0.0
    safe = xp.where(has_excess, excess, delta)
    above = xp.where(has_excess,
                     safe * xp.sqrt(-xp.expm1(-(safe / delta) * (safe / delta))), 0.0)
    below = t_peak_s * xp.expm1(x_no_root)  # t = t_peak exp(u/(δ t_peak)) − t_peak
    return t_peak_s + xp.where(stick, above, below)


def continued_by_regime(*, t_root_s, regime, t_peak_s, gap_N, curvature_N_s2):
    """:func:`continued_stick_time` of rows of any :class:`Regime` [s].

    The root where the row sticks and slips, the continuation past the tangency
    where it slides steadily, and 0 where it never slips (``F_max = F_min``, the
    no-slip value). NumPy or PyTensor: the likelihood's stick time
    (:func:`.stick_ops.continued_stick_time_graph`,
    :func:`.stick_ops.slider_continued_stick_time_tensor`) and its predictive check
    (:func:`slider_continued_rows`) are this one function.
    """
    xp = namespace(t_root_s, t_peak_s, gap_N, curvature_N_s2)
    t = continued_stick_time(t_root_s=t_root_s, stick=xp.eq(regime, Regime.STICK_SLIP),
                             t_peak_s=t_peak_s, gap_N=gap_N, curvature_N_s2=curvature_N_s2)
    return xp.where(xp.eq(regime, Regime.NEVER_SLIPS), 0.0, t)


def slider_continued_rows(v, fmin, normal_load, mu0, beta, stiffness):
    """A slider's stick time continued through the transition, in NumPy [s].

    The value of :func:`.stick_ops.slider_continued_stick_time_tensor`, the slider
    likelihood's stick time, for rows as :func:`slider_rows` takes them (unchecked,
    broadcasting). Returns ``(t, regime)``.
    """
    v, fmin, normal_load, mu0, beta, stiffness = np.broadcast_arrays(
        *(np.asarray(a, dtype=float) for a in (v, fmin, normal_load, mu0, beta, stiffness)))
    t_root, regime = slider_rows(v, fmin, normal_load, mu0, beta, stiffness)
    kw = dict(velocity_um_s=v, force_min_N=fmin, stiffness_N_m=stiffness,
              normal_load_N=normal_load, mu_s0=mu0, beta_s=beta)
    t_peak, gap = slider_peak_gap(**kw)
    curvature = slider_peak_curvature(t_peak_s=t_peak, normal_load_N=normal_load, beta_s=beta)
    t = continued_by_regime(t_root_s=t_root, regime=regime, t_peak_s=t_peak, gap_N=gap,
                            curvature_N_s2=curvature)
    return t, regime


def slider_peak_curvature(*, t_peak_s, normal_load_N, beta_s):
    """``c = −g″(t_peak) = F_N βs / (t_peak² ln 10)`` of a slider [N/s²] (``= kV/t_peak``
    where ``t_peak`` is not held at the floor)."""
    return normal_load_N * beta_s / (t_peak_s * t_peak_s * math.log(10.0))
