"""Physical parameters of the fish (Table I) and the coefficients derived from them.

The Appendix of the paper, eqs (30)-(38), defines the coefficients c1...c6 and the masses
m1, m2 and the inertia J that appear in the equations of motion (13)-(15). They are computed
here, once, from :class:`FishParams`; nothing else in the package types them again.

Conventions
-----------
* Added masses.  Section II takes the added masses as "10 % of the body mass in every
  direction".  With the usual sign convention the added-mass derivatives are negative,
  X_v̇cx = Y_v̇cy = -added_mass_ratio * m_b, so (36)-(37) give
  m1 = m2 = (1 + added_mass_ratio) * m_b.  Separate ratios per axis may be set
  (``added_mass_ratio_x``/``_y``), which makes the Munk term (m1 - m2)/J v_cx v_cy of (15)
  non-zero; the model keeps that term in any case.
* Inertia.  Table I lists J = 0.0005 kg m² under the symbol of (38): the inertia that enters
  (15) and the Appendix coefficients, added inertia included.  It is used as that J.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field


def _p(default: float, symbol: str, unit: str, text: str, *, positive: bool = True):
    return field(default=default, metadata={"symbol": symbol, "unit": unit, "text": text,
                                            "positive": positive})


@dataclass(frozen=True)
class FishParams:
    """Table I of the paper, SI units.  Every field carries the paper's symbol and unit
    in its metadata (``dataclasses.fields(FishParams)[i].metadata``)."""

    m_b: float = _p(0.3, "m_b", "kg", "mass of the main body")
    m_star: float = _p(4.42, "m^*", "kg/m", "virtual mass per unit length of the caudal fin, (5)")
    l1: float = _p(0.07, "l_1", "m", "distance from the centre of mass to the tail joint, (11)")
    l2: float = _p(0.05, "l_2", "m", "caudal fin length, (7)-(8)")
    J: float = _p(0.0005, "J", "kg m^2", "yaw inertia of (38), added inertia included")
    S_A: float = _p(0.011, "S_A", "m^2", "reference surface area, (4)")
    C_D: float = _p(2.44, "C_D", "-", "drag force coefficient of the main body, (4)")
    C_L: float = _p(3.41, "C_L", "-", "lift force coefficient of the main body, (4)")
    K_D: float = _p(0.00065, "K_D", "kg m^2", "drag moment coefficient, (4)")
    rho: float = _p(1000.0, "rho", "kg/m^3", "density of the water, (4)")
    added_mass_ratio: float = _p(0.1, "-X_v̇cx/m_b", "-",
                                 "added mass as a fraction of m_b in every direction (section II)",
                                 positive=False)
    added_mass_ratio_x: float | None = _p(None, "-X_v̇cx/m_b", "-",
                                          "surge added-mass ratio; default added_mass_ratio",
                                          positive=False)
    added_mass_ratio_y: float | None = _p(None, "-Y_v̇cy/m_b", "-",
                                          "sway added-mass ratio; default added_mass_ratio",
                                          positive=False)

    def __post_init__(self):
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if value is None:
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise TypeError(f"fish.{f.name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"fish.{f.name} must be finite, got {value!r}")
            if f.metadata["positive"] and value <= 0:
                raise ValueError(f"fish.{f.name} must be > 0 ({f.metadata['unit']}), got {value!r}")
            if not f.metadata["positive"] and not (0 <= value < 10):
                raise ValueError(f"fish.{f.name} must be in [0, 10), got {value!r}")

    @property
    def coefficients(self) -> "Coefficients":
        return Coefficients.from_params(self)

    def as_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
                if getattr(self, f.name) is not None}


@dataclass(frozen=True)
class Coefficients:
    """The Appendix coefficients, eqs (30)-(38), SI units."""

    c1: float  #: 0.5 rho S_A C_D (30) [kg/m]
    c2: float  #: 0.5 rho S_A C_L (31) [kg/m]
    c3: float  #: 0.5 m* l2^2 (32) [kg m]
    c4: float  #: K_D / J (33) [-]  (ω̇ = -c4 ω|ω| has units 1/rad)
    c5: float  #: l2^2 m* l1 / (2 J) (34) [-]
    c6: float  #: m* l2^3 / (3 J) (35) [-]
    m1: float  #: m_b - X_v̇cx (36) [kg]
    m2: float  #: m_b - Y_v̇cy (37) [kg]
    J: float   #: I_c - N_ω̇z (38) [kg m^2]

    @classmethod
    def from_params(cls, p: FishParams) -> "Coefficients":
        rx = p.added_mass_ratio if p.added_mass_ratio_x is None else p.added_mass_ratio_x
        ry = p.added_mass_ratio if p.added_mass_ratio_y is None else p.added_mass_ratio_y
        return cls(
            c1=0.5 * p.rho * p.S_A * p.C_D,
            c2=0.5 * p.rho * p.S_A * p.C_L,
            c3=0.5 * p.m_star * p.l2 ** 2,
            c4=p.K_D / p.J,
            c5=p.l2 ** 2 * p.m_star * p.l1 / (2.0 * p.J),
            c6=p.m_star * p.l2 ** 3 / (3.0 * p.J),
            m1=(1.0 + rx) * p.m_b,
            m2=(1.0 + ry) * p.m_b,
            J=p.J,
        )

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


TABLE_I = FishParams()
