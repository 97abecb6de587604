"""Geometry and material constants of the experiment, with the paper's values.

Ovarlez, Kolb & Clément, "Rheology of a confined granular material": steel
beads (d = 1.58 mm) in a duralumin cylinder of radius R = 18 mm, compacity
0.625 in steady state, force probe of stiffness 40000 N/m, slider normal load
2 N. Every forward function takes these explicitly (never from a global), and
every output records the values used via :meth:`Constants.as_dict`.
"""

import math
from dataclasses import asdict, dataclass, fields, replace

__all__ = ["Constants", "PAPER"]


@dataclass(frozen=True, kw_only=True)
class Constants:
    """Constants of one experimental set-up (SI units unless the name says).

    Attributes
    ----------
    radius_m : float
        Cylinder radius R [m].
    bead_density_kg_m3 : float
        Density of the bead material [kg/m³] (steel: 7800).
    compacity : float
        Packing fraction ν of the column [-]; bulk density ρ = ν·ρ_bead.
    gravity_m_s2 : float
        Gravitational acceleration g [m/s²].
    stiffness_N_m : float
        Stiffness k of the force probe in series with the piston [N/m].
    normal_load_N : float
        Normal load F_N of the slider on the wall [N].
    v_ref_um_s : float
        Reference velocity V_ref of the friction laws [µm/s].
    rh_ref_pct : float
        Reference relative humidity RH_ref of the friction laws [%].
    """

    radius_m: float = 0.018
    bead_density_kg_m3: float = 7800.0
    compacity: float = 0.625
    gravity_m_s2: float = 9.81
    stiffness_N_m: float = 40000.0
    normal_load_N: float = 2.0
    v_ref_um_s: float = 1.0
    rh_ref_pct: float = 40.0

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "rh_ref_pct":
                ok = 0.0 <= value <= 100.0
            else:
                ok = math.isfinite(value) and value > 0
            if not ok:
                raise ValueError(f"constant {f.name}={value!r} is not physical")

    @property
    def bulk_density_kg_m3(self) -> float:
        """Bulk density ρ = ν·ρ_bead of the column [kg/m³]."""
        return self.compacity * self.bead_density_kg_m3

    @property
    def weight_per_height_N_m(self) -> float:
        """Hydrostatic weight per unit height ρ g π R² [N/m]."""
        return self.bulk_density_kg_m3 * self.gravity_m_s2 * math.pi * self.radius_m**2

    def as_dict(self) -> dict:
        """The constants as a plain dict, for recording in outputs."""
        return asdict(self)

    def with_values(self, **changes) -> "Constants":
        """A copy with some constants changed (validated again)."""
        return replace(self, **changes)


PAPER = Constants()
