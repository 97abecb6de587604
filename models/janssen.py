"""Janssen force on the piston, equation (1) of Ovarlez, Kolb & Clément.

For a column of height ``H`` in a cylinder of radius ``R``, with the wall
friction fully mobilised in direction ``ε``::

    W(H) = ρ g π R² H                  hydrostatic weight, ρ = ν ρ_bead
    x    = 2 K µ H / R = H / λ,        λ = R / (2 K µ)
    F_ε  = W(H) · exprel(ε x),         exprel(z) = (eᶻ − 1)/z

``ε = +1``: the piston pushes the column up, friction acts downwards and the
force grows exponentially with ``H``; ``ε = −1``: the piston moves down,
friction acts upwards and the force saturates at ``ρ g π R² λ``. ``K`` and
``µ`` enter only through the product ``p = K·µ``, which is the argument here.

The same balance read inside the column gives the vertical stress at a depth
``h`` below the free surface, ``σ_zz(h) = ρ g h · exprel(ε·2K µ h/R)`` (at
``h = H`` times ``πR²`` it is ``F_ε``), and a wall normal-stress sensor there
reads ``σ_rr = K·σ_zz``: the one measurement that sees ``K`` apart from ``K·µ``
(:func:`log_wall_stress`, DESIGN.md §7).

All functions run on NumPy and PyTensor inputs and broadcast.
"""

import numpy as np

from .backend import namespace
from .constants import PAPER, Constants
from .special import dlog_exprel, exprel, log_exprel

__all__ = [
    "hydrostatic_weight",
    "janssen_argument",
    "log_janssen_force",
    "janssen_force",
    "saturation_force",
    "invert_janssen",
    "log_wall_stress",
]


def hydrostatic_weight(height_m, *, constants: Constants = PAPER):
    """Weight ``W(H) = ρ g π R² H`` of a column of height ``H`` [N]."""
    return constants.weight_per_height_N_m * height_m


def janssen_argument(height_m, *, p, constants: Constants = PAPER):
    """``x = 2 p H / R`` with ``p = K·µ`` (dimensionless; ``H/λ``)."""
    return 2.0 * p * height_m / constants.radius_m


def log_janssen_force(height_m, *, p, direction=1, constants: Constants = PAPER):
    """Natural log of the Janssen force ``F_ε`` on the piston, eq. (1).

    Parameters
    ----------
    height_m : array_like or TensorVariable
        Column height ``H`` [m], positive.
    p : array_like or TensorVariable
        Product ``K·µ`` of the stress redirection coefficient and the wall
        friction coefficient [-].
    direction : array_like, +1 or -1
        ``ε``: +1 when the piston pushes the column up (friction mobilised
        downwards), −1 when it moves down (friction mobilised upwards).
    constants : Constants
        Geometry and material constants (R, ρ, g).

    Returns
    -------
    same type as the inputs
        ``log F_ε`` with ``F`` in N. Finite, with finite gradients, for
        ``|x|`` from 0 to 10⁴ and both signs of ``ε``.
    """
    xp = namespace(height_m, p, direction)
    x = janssen_argument(height_m, p=p, constants=constants)
    return xp.log(hydrostatic_weight(height_m, constants=constants)) + log_exprel(
        direction * x
    )


def janssen_force(height_m, *, p, direction=1, constants: Constants = PAPER):
    """Janssen force ``F_ε = W(H)·exprel(ε·2pH/R)`` on the piston [N], eq. (1).

    Written as ``W·exp(log exprel)`` rather than ``exp(log F)`` so that ``p = 0``
    gives ``W`` exactly (``exp(log W)`` is off by an ulp, which made the
    hydrostatic force of ``ε = −1`` invert to NaN instead of ``p = 0``).
    """
    x = janssen_argument(height_m, p=p, constants=constants)
    return hydrostatic_weight(height_m, constants=constants) * exprel(direction * x)


def saturation_force(*, p, constants: Constants = PAPER):
    """Limit of ``F₋₁`` for a tall column, ``ρ g π R² λ`` with ``λ = R/(2p)`` [N]."""
    return constants.weight_per_height_N_m * constants.radius_m / (2.0 * p)


def log_wall_stress(height_m, sensor_height_m, *, K, p, direction=1,
                    constants: Constants = PAPER):
    """Natural log of the wall normal stress ``σ_rr = K·σ_zz`` at a sensor [Pa].

    Janssen's balance on a slice at depth ``h`` below the free surface of a
    column pushed in direction ``ε`` (DESIGN.md §2, the profile behind eq. (1)):
    ``dσ_zz/dh = ρg + ε (2Kµ/R) σ_zz``, ``σ_zz(0) = 0``, so ::

        σ_zz(h) = ρ g h · exprel(ε · 2 p h / R),      h = H − z_sensor
        σ_rr    = K · σ_zz(h)

    At ``h = H``, ``πR² σ_zz`` is the piston force ``F_ε`` of eq. (1).

    Parameters
    ----------
    height_m : array_like or TensorVariable
        Column height ``H`` [m].
    sensor_height_m : array_like or TensorVariable
        Height ``z`` of the sensor above the piston [m], ``0 ≤ z < H``.
    K : array_like or TensorVariable
        Stress redirection coefficient (Janssen's K) [-], positive.
    p : array_like or TensorVariable
        Product ``K·µ`` [-].
    direction : array_like, +1 or -1
        ``ε`` as in :func:`log_janssen_force`.
    constants : Constants
        Geometry and material constants (R, ρ, g).

    Returns
    -------
    same type as the inputs
        ``log σ_rr`` with ``σ_rr`` in Pa; finite with finite gradients wherever
        :func:`log_janssen_force` is (``log exprel`` carries the exponential).
    """
    xp = namespace(height_m, sensor_height_m, K, p, direction)
    depth = height_m - sensor_height_m
    rho_g = constants.bulk_density_kg_m3 * constants.gravity_m_s2
    x = janssen_argument(depth, p=p, constants=constants)
    return xp.log(K) + xp.log(rho_g * depth) + log_exprel(direction * x)


def invert_janssen(force_N, height_m, *, direction=1, constants: Constants = PAPER,
                   rtol=1e-13, max_iter=100):
    """Invert eq. (1): the product ``p = K·µ`` that gives force ``F`` at height ``H``.

    This is the paper's inversion of a measured force into ``K·µ`` (used for
    µs(t_stick) in Fig. 3b and as a non-Bayesian estimate). NumPy only.

    Parameters
    ----------
    force_N, height_m : array_like
        Measured force [N] and column height [m], positive, broadcastable.
    direction : array_like, +1 or -1
        ``ε`` of the measurement.
    rtol : float
        Relative tolerance on ``x``.
    max_iter : int
        Newton iterations at most.

    Returns
    -------
    ndarray
        ``p``; NaN where no ``p ≥ 0`` gives that force (for ``ε = +1`` a force
        below ``W``; for ``ε = −1`` a force above ``W`` or ≤ 0).
    """
    force_N, height_m, direction = np.broadcast_arrays(
        np.asarray(force_N, float), np.asarray(height_m, float), np.asarray(direction, float)
    )
    # Solve log exprel(z) = log(F/W) for z = ε x; log exprel is increasing.
    target = np.log(force_N / hydrostatic_weight(height_m, constants=constants))
    with np.errstate(invalid="ignore", over="ignore"):  # where() evaluates both branches
        z = np.where(target > 0, target + np.log1p(target), -np.expm1(-target))  # rough start
        z = np.where(target < 0, -np.exp(-target), z)
    for _ in range(max_iter):
        step = (log_exprel(z) - target) / dlog_exprel(z)
        z = z - step
        if np.all(np.abs(step) <= rtol * (1 + np.abs(z))):
            break
    x = direction * z
    p = x * constants.radius_m / (2.0 * height_m)
    return np.where(np.isfinite(p) & (p >= 0), p, np.nan)
