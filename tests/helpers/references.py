"""mpmath references written from the equations of DESIGN.md §2, independent of janssen.models.

Each reference is the formula itself in mpmath at :data:`DPS` decimal digits,
without importing any formula from ``janssen.models``: only the constants
(R, ρ, g, k of :data:`janssen.models.PAPER`) are shared. They are the "truth"
the float64 implementations are tested against.
"""

import mpmath
from janssen.models import PAPER

#: Decimal digits of the mpmath references (the issue asks for at least 40).
DPS = 50
mp = mpmath.mp
mp.dps = DPS


def mpf(x):
    """Exact mpmath copy of a float64 (an mpmath number passes through unchanged)."""
    return x if isinstance(x, mpmath.mpf) else mp.mpf(float(x))


def mp_log_exprel(z):
    """``log((eᶻ − 1)/z)``, with its limit 0 at ``z = 0``."""
    z = mpf(z)
    if z == 0:
        return mp.mpf(0)
    return mp.log(mp.expm1(z) / z)


def mp_dlog_exprel(z):
    """``d/dz log((eᶻ − 1)/z)`` by mpmath's high-precision numerical differentiation."""
    with mp.workdps(DPS):
        return mp.diff(mp_log_exprel, mpf(z))


def mp_weight(height, constants=PAPER):
    """``ρ g π R² H`` [N], with ``ρ = ν ρ_bead``."""
    c = constants
    return (mpf(c.compacity) * mpf(c.bead_density_kg_m3) * mpf(c.gravity_m_s2) * mp.pi
            * mpf(c.radius_m) ** 2 * height)


def mp_janssen(height, p, direction, constants=PAPER):
    """Janssen force ``W(H)·(e^{εx} − 1)/(εx)``, ``x = 2pH/R`` [N], eq. (1)."""
    height, p, direction = mpf(height), mpf(p), mpf(direction)
    z = direction * 2 * p * height / mpf(constants.radius_m)
    w = mp_weight(height, constants)
    return w if z == 0 else w * mp.expm1(z) / z


def _mp_strength_and_slope(t, height, p_s0, q_s, constants):
    """``S(t)`` and ``dS/dt`` with ``K µs(t) = p_s0 + q_s log10 t``; slope from exprel′."""
    r = mpf(constants.radius_m)
    x = 2 * (p_s0 + q_s * mp.log10(t)) * height / r
    w = mp_weight(height, constants)
    if x == 0:
        s, ds_dx = w, w / 2
    else:
        s = w * mp.expm1(x) / x
        ds_dx = w * (mp.exp(x) * (x - 1) + 1) / x**2
    dx_dt = 2 * q_s * height / (r * t * mp.log(10))
    return s, ds_dx * dx_dt


class StickProblem:
    """``g(t) = S(t) − F_min − k V t`` written in mpmath for one row (SI inside)."""

    def __init__(self, *, velocity_um_s, force_min_N, height_m, p_s0, q_s,
                 constants=PAPER):
        self.constants = constants
        self.height, self.p_s0, self.q_s = mpf(height_m), mpf(p_s0), mpf(q_s)
        self.force_min = mpf(force_min_N)
        self.load_rate = mpf(constants.stiffness_N_m) * mpf(velocity_um_s) / 10**6

    def strength(self, t):
        return _mp_strength_and_slope(t, self.height, self.p_s0, self.q_s, self.constants)

    def gap(self, t):
        return self.strength(t)[0] - self.force_min - self.load_rate * t

    def gap_slope(self, t):
        return self.strength(t)[1] - self.load_rate

    def larger_root(self, *, log10_lo=-8, log10_hi=13, n=400):
        """Largest ``t`` with ``g = 0`` where ``g`` falls through zero, or None.

        Scans a log grid of ``t`` for the last + → − sign change of ``g``,
        then refines inside that bracket (Anderson–Björk, then secant).
        """
        with mp.workdps(DPS):
            grid = [mp.mpf(10) ** (log10_lo + (log10_hi - log10_lo) * mp.mpf(i) / (n - 1))
                    for i in range(n)]
            values = [self.gap(t) for t in grid]
            last = None
            for i in range(n - 1):
                if values[i] > 0 and values[i + 1] <= 0:
                    last = i
            if last is None:
                return None
            lo, hi = grid[last], grid[last + 1]
            root = mp.findroot(self.gap, (lo, hi), solver="anderson", verify=False)
            root = mp.findroot(self.gap, root, solver="secant")
            assert lo <= root <= hi, f"mpmath root {root} left its bracket [{lo}, {hi}]"
            return root

    def tangency(self):
        """The merged double root: ``t_c`` with ``S − t S′ = F_min``, and ``V_c`` [µm/s].

        At the transition ``g = 0`` and ``g′ = 0``, so ``S(t) − t S′(t) = F_min``
        and ``k V_c = S′(t_c)``; ``S − t S′`` increases with ``t`` for ``α < 1``.
        """
        with mp.workdps(DPS):
            def h(t):
                s, ds = self.strength(t)
                return s - t * ds - self.force_min

            grid = [mp.mpf(10) ** (mp.mpf(e) / 4) for e in range(-40, 53)]
            values = [h(t) for t in grid]
            i = next(i for i in range(len(grid) - 1) if values[i] < 0 <= values[i + 1])
            t_c = mp.findroot(h, (grid[i], grid[i + 1]), solver="anderson")
            t_c = mp.findroot(h, t_c, solver="secant")
            v_c = self.strength(t_c)[1] / mpf(self.constants.stiffness_N_m) * 10**6
            return t_c, v_c


__all__ = ["DPS", "StickProblem", "mp", "mp_dlog_exprel", "mp_janssen", "mp_log_exprel",
           "mp_weight", "mpf"]
