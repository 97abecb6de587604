"""Friction laws of the beads on the duralumin wall (DESIGN.md §2).

Logs are base 10: the paper's ``α = 2·log(e)·H·K·βs/R`` implies it::

    µd(V, RH) = µd_ref + b·log10(V/V_ref) + c_rh·(RH − RH_ref)
    µs(t)     = µs0 + βs·log10(t / 1 s)          µs0 is µs at t = 1 s
    µs        = tan θ                             tripod on a tilted plate
    α         = 2·log10(e)·H·K·βs / R             effective power law S ∝ t^α
    x(RH)     = x + c_rh·(RH − RH_ref)            humidity on µs0 and on βs
    βs(RH)    = max(βs + c_rh_βs·(RH − RH_ref), 0)  aging never weakens
    F_min(V)  = f_min + f_min_slope·log10(V/V_ref)  force after a slip [N]

All functions run on NumPy and PyTensor inputs and broadcast.
"""

import math

from .backend import namespace
from .constants import PAPER, Constants

__all__ = ["mu_dynamic", "mu_dynamic_at", "velocity_decades", "humidity_offset",
           "mu_static_aged",
           "aging_exponent", "aging_exponent_of_product", "mu_from_tilt", "humidity_law",
           "humidity_law_at", "aging_rate_at", "force_min_level", "force_min_at"]

LOG10_E = math.log10(math.e)


def mu_dynamic(velocity_um_s, rh_pct=None, *, mu_ref, b, c_rh=0.0,
               constants: Constants = PAPER):
    """Dynamic friction coefficient ``µd(V, RH)`` (velocity strengthening).

    Parameters
    ----------
    velocity_um_s : array_like or TensorVariable
        Sliding velocity ``V`` [µm/s], positive.
    rh_pct : array_like, optional
        Relative humidity [%]; ``None`` means ``RH_ref`` (no humidity term).
    mu_ref : float or TensorVariable
        ``µd`` at ``V_ref`` and ``RH_ref`` [-].
    b : float or TensorVariable
        Velocity strengthening per decade of ``V`` [-].
    c_rh : float or TensorVariable
        Humidity slope [1/%].
    constants : Constants
        Supplies ``V_ref`` [µm/s] and ``RH_ref`` [%].
    """
    return mu_dynamic_at(velocity_decades(velocity_um_s, constants=constants),
                         humidity_offset(rh_pct, constants=constants),
                         mu_ref=mu_ref, b=b, c_rh=c_rh)


def velocity_decades(velocity_um_s, *, constants: Constants = PAPER):
    """``d = log10(V/V_ref)`` [decades], where the laws see a velocity ``V`` [µm/s].

    The models take these offsets (and :func:`humidity_offset`'s) as data, computed
    here in NumPy from a file's columns, so that neither reference is a constant of
    their graphs: a change of ``V_ref`` or ``RH_ref`` is new data for the same
    compiled model (:meth:`janssen.models.model_builder.Builder.covariate`). NumPy
    or PyTensor; ``constants`` supplies ``V_ref`` [µm/s].
    """
    xp = namespace(velocity_um_s)
    return xp.log10(velocity_um_s / constants.v_ref_um_s)


def humidity_offset(rh_pct, *, constants: Constants = PAPER):
    """``ΔRH = RH − RH_ref`` [%] (see :func:`velocity_decades`); ``None`` (no RH column)
    gives the number 0.0, which adds no humidity term."""
    return 0.0 if rh_pct is None else rh_pct - constants.rh_ref_pct


def mu_dynamic_at(decades, rh_offset=0.0, *, mu_ref, b, c_rh=0.0):
    """``µd = µd_ref + b·d + c_rh·ΔRH`` at the offsets :func:`velocity_decades` and
    :func:`humidity_offset`.

    The one writing of the dynamic friction law (DESIGN.md §2): :func:`mu_dynamic`
    and the models' column and slider likelihoods call it.

    Parameters
    ----------
    decades : float, array_like or TensorVariable
        ``d = log10(V/V_ref)`` [decades].
    rh_offset : float, array_like or TensorVariable
        ``ΔRH = RH − RH_ref`` [%]; the number 0 adds no term.
    mu_ref, b, c_rh : float or TensorVariable
        ``µd`` at the references [-], its change per decade of ``V`` [-] and per
        per cent of RH [1/%].
    """
    mu = mu_ref + b * decades
    if isinstance(rh_offset, int | float) and rh_offset == 0:
        return mu
    return mu + c_rh * rh_offset


def mu_static_aged(stick_time_s, *, mu_s0, beta_s):
    """Static friction after a stick time ``t``: ``µs0 + βs·log10(t / 1 s)``.

    Parameters
    ----------
    stick_time_s : array_like or TensorVariable
        Time at rest ``t`` [s], positive.
    mu_s0 : float or TensorVariable
        ``µs`` at ``t = 1 s`` [-].
    beta_s : float or TensorVariable
        Aging rate per decade of ``t`` [-].
    """
    xp = namespace(stick_time_s, mu_s0, beta_s)
    return mu_s0 + beta_s * xp.log10(stick_time_s)


def aging_exponent(height_m, *, K, beta_s, constants: Constants = PAPER):
    """Effective power-law exponent ``α = 2·log10(e)·H·K·βs / R`` [-].

    For a tall column the strength grows as ``S(t) ∝ t^α``; ``α < 1`` keeps
    the stick-time problem concave (one slip per loading).
    """
    return aging_exponent_of_product(height_m, K * beta_s, constants.radius_m)


def aging_exponent_of_product(height_m, q_s, radius_m):
    """``α = 2·log10(e)·H·q_s / R`` [-] from the identified product ``q_s = K·βs``.

    The one writing of α: :func:`aging_exponent`, the stick-time solver
    (:mod:`.stick_loops`, also compiled by Numba, which is why the arguments
    are positional: Numba does not compile keyword-only ones) and the ``alpha``
    deterministic of the stick-slip scene call it.

    Parameters
    ----------
    height_m : float, array_like or TensorVariable
        Column height ``H`` [m].
    q_s : float, array_like or TensorVariable
        ``K·βs``, aging per decade of the stick time [-].
    radius_m : float
        Column radius ``R`` [m].
    """
    return 2.0 * LOG10_E * height_m * q_s / radius_m


def mu_from_tilt(tilt_deg):
    """Static friction of a tripod from its sliding angle ``θ`` [deg]: ``µs = tan θ``."""
    xp = namespace(tilt_deg)
    return xp.tan(tilt_deg * (math.pi / 180.0))


def humidity_law(rh_pct, *, value, c_rh, constants: Constants = PAPER):
    """A friction parameter at humidity ``RH``: ``value + c_rh·(RH − RH_ref)``.

    The linear humidity law of DESIGN.md §2, on ``µs0`` (slope ``c_rh_s``) and on
    the aging rate ``βs`` (slope ``c_rh_beta_s``): the paper finds aging strongly
    humidity-dependent (ΔF against RH at 50 nm/s).

    Parameters
    ----------
    rh_pct : array_like or TensorVariable
        Relative humidity [%].
    value : float, array_like or TensorVariable
        The parameter at ``RH_ref``.
    c_rh : float or TensorVariable
        Its slope [1/%].
    constants : Constants
        Supplies ``RH_ref`` [%].
    """
    return humidity_law_at(humidity_offset(rh_pct, constants=constants), value=value,
                           c_rh=c_rh)


def humidity_law_at(rh_offset, *, value, c_rh):
    """``value + c_rh·ΔRH`` at ``ΔRH = RH − RH_ref`` (:func:`humidity_offset`): the one
    writing of :func:`humidity_law`, which the stick-slip likelihood calls with its rows'
    offsets as data."""
    return value + c_rh * rh_offset


def aging_rate_at(rh_offset, *, value, c_rh):
    """The aging rate at a humidity, ``βs(RH) = max(βs + c_rh_βs·ΔRH, 0)`` [per decade].

    The one writing of the aging rate's humidity law: the stick-slip likelihood
    (:mod:`.scene_stickslip`) and every quantity reported from its posterior (``--at``,
    α, its local exponent and ``V_c``) call it, so that they describe the model that
    was fitted. A linear slope would make aging negative (the strength falling with
    the stick time) beyond some RH; the model has no such rows, it gives them no
    aging. ``value`` and ``c_rh`` may be ``βs`` and its slope or the products
    ``K·βs`` and ``K·c_rh_βs`` (``K > 0`` commutes with the clip).

    Parameters
    ----------
    rh_offset : float, array_like or TensorVariable
        ``ΔRH = RH − RH_ref`` [%] (:func:`humidity_offset`).
    value : float, array_like or TensorVariable
        ``βs`` (or ``K·βs``) at ``RH_ref`` [-], non-negative.
    c_rh : float, array_like or TensorVariable
        Its humidity slope [1/%].
    """
    xp = namespace(rh_offset, value, c_rh)
    return xp.maximum(humidity_law_at(rh_offset, value=value, c_rh=c_rh), 0.0)


def force_min_level(velocity_um_s, *, f_min, f_min_slope=0.0, constants: Constants = PAPER):
    """The force after a slip, ``F_min(V) = f_min + f_min_slope·log10(V/V_ref)`` [N].

    The paper (Fig. 3) finds ``F_min`` constant in ``V`` ("no noticeable
    variation"); the slope lets the data test that against zero.

    Parameters
    ----------
    velocity_um_s : array_like or TensorVariable
        Driving velocity ``V`` [µm/s], positive.
    f_min : float or TensorVariable
        The level at ``V_ref`` [N].
    f_min_slope : float or TensorVariable
        Change per decade of ``V`` [N].
    constants : Constants
        Supplies ``V_ref`` [µm/s].
    """
    return force_min_at(velocity_decades(velocity_um_s, constants=constants), f_min=f_min,
                        f_min_slope=f_min_slope)


def force_min_at(decades, *, f_min, f_min_slope=0.0):
    """``F_min = f_min + f_min_slope·d`` [N] at ``d = log10(V/V_ref)`` (see
    :func:`force_min_level`, which calls it, as the stick-slip likelihood does)."""
    return f_min + f_min_slope * decades
