"""Path constraints: what the fish's centre of mass must keep to, one class per kind.

A constraint is the extension point for anything the plan must respect along the path (see
CONTRIBUTING.md, "Adding a constraint").  Each carries, in one class:

* ``key`` — its problem key (``tank.obstacles[0]``), which the active list, the verdict and
  the certificate's violations name;
* :meth:`~Constraint.nlp_rows` — its rows of the collocation NLP on the centre of mass at
  every node and collocation point (:class:`fishocp.ocp.Transcription` appends them), backed
  off by :data:`fishocp.ocp.WALL_BACKOFF_M` so that the re-simulated fish between the points
  keeps them too;
* :meth:`~Constraint.violations` — its check in the certificate, on the re-simulated fish;
* :meth:`~Constraint.active` — whether a plan touches it;
* :meth:`~Constraint.draw` — its overlay on the path figure.

:func:`of_tank` builds a problem's constraints from its ``tank:`` section.  The tank's walls
are still box bounds of the NLP's states (:class:`fishocp.spec.TankSpec`), and the tail limits
rows of their own (:meth:`fishocp.ocp.Transcription.limit_rows`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .spec import TANK_EDGE_SLACK_M


class Constraint:
    """The protocol of a path constraint (module docstring)."""

    key: str = ""

    def nlp_rows(self, X, Y, backoff: float):
        """(rows, lower, upper): CasADi rows on the centre of mass X, Y [m] (row vectors over
        the NLP's points), scaled to order one, and their bounds, ``backoff`` [m] inside."""
        raise NotImplementedError

    def violations(self, t, X, Y, slack: float = TANK_EDGE_SLACK_M) -> list[dict]:
        """Where the points (X, Y) [m] at times ``t`` [s] break it by more than ``slack``
        [m]: ``[{"wall": key, "by_m", "at_s", "first_s", "where_m"}]`` (empty: kept)."""
        raise NotImplementedError

    def active(self, X, Y, within: float) -> bool:
        """Whether the points come within ``within`` [m] of the constraint's bound."""
        raise NotImplementedError

    def draw(self, ax) -> None:
        """Its overlay on a path figure."""

    def summary(self) -> dict:
        raise NotImplementedError


@dataclass(frozen=True)
class CircularObstacle(Constraint):
    """An obstacle in the tank, a disc of ``radius`` [m] at ``center`` [m]: the centre of mass
    keeps ``margin`` [m] from its edge (the tank's, :attr:`~fishocp.spec.TankSpec.inset`: as
    from a wall, the fish's reach added for ``points: outline``)."""

    center: tuple[float, float]
    radius: float
    margin: float
    index: int = 0

    @property
    def key(self) -> str:
        return f"tank.obstacles[{self.index}]"

    @property
    def clearance(self) -> float:
        """The distance [m] the centre of mass keeps from the obstacle's centre."""
        return self.radius + self.margin

    def distance(self, X, Y) -> np.ndarray:
        """How far [m] the points are outside the clearance (negative: inside)."""
        return np.hypot(np.asarray(X, float) - self.center[0],
                        np.asarray(Y, float) - self.center[1]) - self.clearance

    def nlp_rows(self, X, Y, backoff: float):
        c = self.clearance
        rows = ((X - self.center[0]) ** 2 + (Y - self.center[1]) ** 2) / c ** 2
        return rows, ((c + backoff) / c) ** 2, math.inf

    def violations(self, t, X, Y, slack: float = TANK_EDGE_SLACK_M) -> list[dict]:
        over = -self.distance(X, Y)
        bad = np.flatnonzero(over > slack)
        if not bad.size:
            return []
        i = bad[np.argmax(over[bad])]
        return [{"wall": self.key, "by_m": float(over[i]), "at_s": float(np.asarray(t)[i]),
                 "first_s": float(np.asarray(t)[bad[0]]),
                 "where_m": [float(np.asarray(X)[i]), float(np.asarray(Y)[i])]}]

    def active(self, X, Y, within: float) -> bool:
        return bool(np.any(self.distance(X, Y) <= within))

    def draw(self, ax) -> None:
        from matplotlib.patches import Circle

        first = self.index == 0
        ax.add_patch(Circle(self.center, self.radius, facecolor="0.6", edgecolor="0.2",
                            lw=0.8, zorder=1, label="obstacle" if first else None))
        ax.add_patch(Circle(self.center, self.clearance, fill=False, ls="--", lw=0.7,
                            edgecolor="0.35", zorder=1,
                            label=f"obstacle less the margin ({self.margin:g} m)"
                            if first else None))

    def summary(self) -> dict:
        return {"key": self.key, "center_m": list(self.center), "radius_m": self.radius,
                "margin_m": self.margin, "clearance_m": self.clearance}


def of_tank(tank) -> list[Constraint]:
    """The constraints of a problem's ``tank:`` (:class:`~fishocp.spec.TankSpec`; None: none):
    its obstacles."""
    if tank is None:
        return []
    return [CircularObstacle(tuple(c), float(r), tank.inset, i)
            for i, (c, r) in enumerate(tank.obstacles)]


def violations(tank, t, X, Y) -> list[dict]:
    """The walls and every constraint of ``tank`` the points (X, Y) at ``t`` break."""
    if tank is None:
        return []
    out = tank.outside(t, X, Y)
    for c in of_tank(tank):
        out += c.violations(t, X, Y)
    return out
