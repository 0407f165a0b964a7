"""Path constraints: what the fish's centre of mass must keep to, one class per kind.

A constraint is the extension point for anything the plan must respect along the path (see
CONTRIBUTING.md, "Adding a constraint").  Each carries, in one class:

* ``key`` — its problem key (``tank.obstacles[0]``), which the active list, the verdict and
  the certificate's violations name;
* :meth:`~Constraint.nlp_rows` — its rows of the collocation NLP on the centre of mass at
  every node and collocation point (:class:`fishocp.transcribe.ocp.Transcription` appends them), backed
  off by :data:`fishocp.transcribe.ocpproblem.WALL_BACKOFF_M` so that the re-simulated fish between the points
  keeps them too;
* :meth:`~Constraint.violations` — its check in the certificate, on the re-simulated fish;
* :meth:`~Constraint.active` — whether a plan touches it;
* :meth:`~Constraint.draw` — its overlay on the path figure.

* :meth:`~Constraint.state_bounds` — for a constraint that is a bound of one state (a wall),
  the box bound the transcription puts on that state instead of rows (Ipopt keeps a box bound
  exactly at every iterate);
* :meth:`~Constraint.refusal` — why a start that breaks it is refused.

The transcription, the certificate, the active list and the closed loop's re-plan call each
constraint on the whole state x = (X, Y, ψ, v_cx, v_cy, ω_z) [m, m, rad, m/s, m/s, rad/s]:
:meth:`~Constraint.rows`, :meth:`~Constraint.check` and :meth:`~Constraint.touches`, which a
constraint of the centre of mass takes from its X, Y methods above, and a constraint of the
velocities (:class:`SpeedLimit`) states itself.  :func:`of_problem` is a problem's one list.

:func:`of_tank` builds a problem's constraints from its ``tank:`` section: its four walls
(:class:`Wall`), then its obstacles (:class:`CircularObstacle`), then its keep-out zones
(:class:`PolygonKeepOut`).  The tail limits are rows
of their own (:meth:`fishocp.transcribe.ocp.Transcription.limit_rows`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fishocp.model.parts import LIMIT_SLACK, TANK_EDGE_SLACK_M

#: the keep-out polygon's rows in the NLP: the largest of its edges' signed distances, made
#: smooth as a log-sum-exp of this length scale [m].  The log-sum-exp exceeds the largest by at
#: most this × ln(number of edges) (0.69 mm for a square), which the rows add to the
#: clearance, so that a plan that keeps them keeps the exact distance: the NLP keeps up to
#: that much more room than the margin, never less.  Measured on a line past a square zone
#: whose margin is 2 mm below the line (its stroke's wiggle reaches 4 mm): 2 mm made the
#: closest path 10.1 mm off (infeasible), where the same wiggle past a disc is certified
KEEP_OUT_SMOOTHING_M = 0.0005


class Constraint:
    """The protocol of a path constraint (module docstring)."""

    key: str = ""

    #: what the re-simulated fish does when it breaks it (the certificate's words)
    breach: str = "crosses it"

    def nlp_rows(self, X, Y, backoff: float):
        """(rows, lower, upper): CasADi rows on the centre of mass X, Y [m] (row vectors over
        the NLP's points), scaled to order one, and their bounds, ``backoff`` [m] inside;
        None for a constraint stated as :meth:`state_bounds`."""
        return None

    def state_bounds(self, backoff: float) -> list:
        """[(state index, lower, upper)]: box bounds [m] on the NLP's states at every point of
        the plan, ``backoff`` [m] inside (empty: stated as rows)."""
        return []

    def refusal(self) -> str:
        """Why a start that breaks it is refused (after "the fish starts at (X, Y) m, ")."""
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

    # ------------------------------------------------ on the whole state (what callers use)
    def rows(self, x, backoff: float):
        """(rows, lower, upper) on the state ``x`` (its six rows, CasADi, in SI units): by
        default :meth:`nlp_rows` on its centre of mass."""
        return self.nlp_rows(x[0], x[1], backoff)

    def check(self, t, x, slack: float = TANK_EDGE_SLACK_M) -> list[dict]:
        """Where the states ``x`` (a sequence of its rows: X, Y [m] first, then ψ and the
        velocities where known) at ``t`` [s] break it: by default :meth:`violations`."""
        return self.violations(t, x[0], x[1], slack)

    def touches(self, x, within: float) -> bool:
        """Whether the states ``x`` come within ``within`` of its bound: by default
        :meth:`active` on the centre of mass."""
        return self.active(x[0], x[1], within)

    def breach_text(self, v: dict) -> str:
        """How far a violation record ``v`` of :meth:`check` goes, in words."""
        return f"by {v['by_m'] * 1e3:.3g} mm"


@dataclass(frozen=True)
class Wall(Constraint):
    """One wall of the tank: the centre of mass keeps to its side of ``bound`` [m], the wall
    less the tank's inset (:attr:`~fishocp.model.parts.TankSpec.allowed`), on ``axis`` (0: X, 1: Y);
    ``side`` "min" (X >= bound) or "max" (X <= bound).  A box bound of that state in the NLP."""

    axis: int
    side: str
    bound: float

    @property
    def key(self) -> str:
        return f"tank.{'xy'[self.axis]} ({self.side} wall)"

    def beyond(self, X, Y) -> np.ndarray:
        """How far [m] the points are beyond the bound (negative: inside)."""
        v = np.asarray((X, Y)[self.axis], float)
        return self.bound - v if self.side == "min" else v - self.bound

    def state_bounds(self, backoff: float) -> list:
        if self.side == "min":
            return [(self.axis, self.bound + backoff, math.inf)]
        return [(self.axis, -math.inf, self.bound - backoff)]

    def violations(self, t, X, Y, slack: float = TANK_EDGE_SLACK_M) -> list[dict]:
        return _worst(self.key, t, X, Y, self.beyond(X, Y), slack)

    def active(self, X, Y, within: float) -> bool:
        return bool(np.any(self.beyond(X, Y) >= -within))

    def draw(self, ax) -> None:
        """Nothing: the tank's figure draws its walls and the allowed region together
        (:func:`fishocp.results.plots.draw_tank`)."""

    def refusal(self) -> str:
        name = "XY"[self.axis]
        return (f"outside the tank's allowed region ({self.key}: {name} "
                f"{'>=' if self.side == 'min' else '<='} {self.bound:g} m, the wall less "
                "tank.margin_m); give a start inside it")

    def summary(self) -> dict:
        return {"key": self.key, "bound_m": self.bound}


def _worst(key, t, X, Y, over, slack) -> list[dict]:
    """A constraint's violation record: the farthest point beyond it by more than ``slack``
    [m] (``over`` [m] how far each point is beyond), and when it first was."""
    bad = np.flatnonzero(over > slack)
    if not bad.size:
        return []
    i = bad[np.argmax(over[bad])]
    return [{"wall": key, "by_m": float(over[i]), "at_s": float(np.asarray(t)[i]),
             "first_s": float(np.asarray(t)[bad[0]]),
             "where_m": [float(np.asarray(X)[i]), float(np.asarray(Y)[i])]}]


@dataclass(frozen=True)
class CircularObstacle(Constraint):
    """An obstacle in the tank, a disc of ``radius`` [m] at ``center`` [m]: the centre of mass
    keeps ``margin`` [m] from its edge (the tank's, :attr:`~fishocp.model.parts.TankSpec.inset`: as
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

    breach = "comes inside its margin"

    def violations(self, t, X, Y, slack: float = TANK_EDGE_SLACK_M) -> list[dict]:
        return _worst(self.key, t, X, Y, -self.distance(X, Y), slack)

    def refusal(self) -> str:
        return (f"inside {self.key}'s margin (within {self.clearance:g} m of its centre "
                f"{list(self.center)}); give a start outside it")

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


@dataclass(frozen=True)
class PolygonKeepOut(Constraint):
    """A keep-out zone in the tank, a convex polygon (a fixture): the centre of mass keeps
    ``margin`` [m] (the tank's :attr:`~fishocp.model.parts.TankSpec.inset`, as from a wall) from
    it.  ``vertices`` [m] are counter-clockwise (the loader orders them).

    In the NLP its row is the largest of the edges' signed distances (outward normals: the
    point is outside exactly where one of them is positive), smoothed as a log-sum-exp of
    :data:`KEEP_OUT_SMOOTHING_M`; the certificate checks the exact Euclidean distance from
    the re-simulated fish to the polygon, which is never less than that largest one.
    """

    vertices: tuple
    margin: float
    index: int = 0

    @property
    def key(self) -> str:
        return f"tank.keep_out[{self.index}]"

    breach = "comes inside its margin"

    def _edges(self):
        """(starts, ends, outward unit normals, offsets): edge i from vertex i to i + 1, the
        point p outside it where n_i · p > d_i."""
        P = np.asarray(self.vertices, float)
        Q = np.roll(P, -1, axis=0)
        e = Q - P
        n = np.stack([e[:, 1], -e[:, 0]], axis=1) / np.hypot(e[:, 0], e[:, 1])[:, None]
        return P, Q, n, np.einsum("ij,ij->i", n, P)

    def signed_distance(self, X, Y) -> np.ndarray:
        """The Euclidean distance [m] of the points from the polygon: outside positive, inside
        the negative distance to its boundary."""
        X, Y = np.asarray(X, float), np.asarray(Y, float)
        P, Q, n, d = self._edges()
        px, py = X[..., None], Y[..., None]
        ex, ey = (Q - P)[:, 0], (Q - P)[:, 1]
        u = np.clip(((px - P[:, 0]) * ex + (py - P[:, 1]) * ey) / (ex ** 2 + ey ** 2), 0.0, 1.0)
        to_edge = np.hypot(px - (P[:, 0] + u * ex), py - (P[:, 1] + u * ey)).min(axis=-1)
        inside = np.all(px * n[:, 0] + py * n[:, 1] - d <= 0.0, axis=-1)
        return np.where(inside, -to_edge, to_edge)

    def distance(self, X, Y) -> np.ndarray:
        """How far [m] the points are outside the margin (negative: inside it)."""
        return self.signed_distance(X, Y) - self.margin

    def nlp_rows(self, X, Y, backoff: float):
        import casadi as ca

        _, _, n, d = self._edges()
        s = [(n[i, 0] * X + n[i, 1] * Y - d[i]) for i in range(len(d))]
        top = s[0]
        for si in s[1:]:
            top = ca.fmax(top, si)
        k = KEEP_OUT_SMOOTHING_M
        lse = top + k * ca.log(sum(ca.exp((si - top) / k) for si in s))
        scale = max(self.margin, 0.01)
        need = self.margin + backoff + k * math.log(len(d))
        return lse / scale, need / scale, math.inf

    def violations(self, t, X, Y, slack: float = TANK_EDGE_SLACK_M) -> list[dict]:
        return _worst(self.key, t, X, Y, -self.distance(X, Y), slack)

    def refusal(self) -> str:
        return (f"inside {self.key}'s margin (within {self.margin:g} m of the polygon "
                f"{[list(v) for v in self.vertices]}); give a start outside it")

    def active(self, X, Y, within: float) -> bool:
        """Within ``within`` [m] of the bound the NLP states (the margin plus the
        log-sum-exp's allowance, :data:`KEEP_OUT_SMOOTHING_M`)."""
        extra = KEEP_OUT_SMOOTHING_M * math.log(len(self.vertices))
        return bool(np.any(self.distance(X, Y) <= within + extra))

    def margin_outline(self, per_corner: int = 12) -> np.ndarray:
        """The boundary [m] of what the centre of mass keeps out of: the polygon grown by the
        margin (its edges moved out, its corners rounded), counter-clockwise."""
        P, _, n, _ = self._edges()
        out = []
        for i in range(len(P)):
            a0 = math.atan2(*n[i - 1][::-1])
            a1 = math.atan2(*n[i][::-1])
            if a1 < a0:
                a1 += 2 * math.pi
            for a in np.linspace(a0, a1, per_corner):
                out.append(P[i] + self.margin * np.array([math.cos(a), math.sin(a)]))
        return np.array(out)

    def draw(self, ax) -> None:
        from matplotlib.patches import Polygon

        first = self.index == 0
        ax.add_patch(Polygon(np.asarray(self.vertices, float), closed=True, facecolor="0.6",
                             edgecolor="0.2", lw=0.8, zorder=1,
                             label="keep-out zone" if first else None))
        ax.add_patch(Polygon(self.margin_outline(), closed=True, fill=False, ls="--", lw=0.7,
                             edgecolor="0.35", zorder=1,
                             label=f"keep-out zone and its margin ({self.margin:g} m)"
                             if first else None))

    def summary(self) -> dict:
        return {"key": self.key, "vertices_m": [list(v) for v in self.vertices],
                "margin_m": self.margin}


#: a speed limit in the NLP and the closed loop's re-plan is this fraction below the limit, so
#: that the re-simulated fish between the collocation points keeps it too
SPEED_BACKOFF = 0.01


@dataclass(frozen=True)
class SpeedLimit(Constraint):
    """``limits.max_speed_m_s``: the body's speed ‖v_c‖ = √(v_cx² + v_cy²) [m/s] stays at or
    below ``max_speed`` at every collocation point (:data:`SPEED_BACKOFF` below it), in the
    certificate's re-simulation and in the closed loop's re-plan."""

    max_speed: float
    key = "limits.max_speed_m_s"
    breach = "swims faster than it"

    def rows(self, x, backoff: float):
        return ((x[3] ** 2 + x[4] ** 2) / self.max_speed ** 2, -math.inf,
                (1.0 - SPEED_BACKOFF) ** 2)

    def speed(self, x) -> np.ndarray:
        return np.hypot(np.asarray(x[3], float), np.asarray(x[4], float))

    def check(self, t, x, slack: float = TANK_EDGE_SLACK_M) -> list[dict]:
        if len(x) < 5:                    # a desired path's points: no velocities to check
            return []
        over = self.speed(x) - self.max_speed
        return _worst(self.key, t, x[0], x[1], over, LIMIT_SLACK * self.max_speed)

    def touches(self, x, within: float) -> bool:
        if len(x) < 5:
            return False
        return bool(np.any(self.speed(x) >= (1.0 - SPEED_BACKOFF - 1e-3) * self.max_speed))

    def violations(self, t, X, Y, slack: float = TANK_EDGE_SLACK_M) -> list[dict]:
        return []                         # not a place: see check()

    def active(self, X, Y, within: float) -> bool:
        return False

    def breach_text(self, v: dict) -> str:
        return f"by {v['by_m'] * 1e3:.3g} mm/s"

    def refusal(self) -> str:
        return (f"swimming faster than {self.key} ({self.max_speed:g} m/s); give a start "
                "within it")

    def summary(self) -> dict:
        return {"key": self.key, "max_speed_m_s": self.max_speed}


def of_problem(problem) -> list[Constraint]:
    """A problem's constraints, the one list the transcription, the certificate, the active
    list and the closed loop iterate: its tank's (:func:`of_tank`), then its limits."""
    return of_tank(problem.tank) + of_limits(getattr(problem, "max_speed", None))


def of_limits(max_speed: float | None) -> list[Constraint]:
    """The constraints of a problem's ``limits:`` (``max_speed_m_s`` [m/s]; None: none)."""
    return [SpeedLimit(float(max_speed))] if max_speed is not None else []


def of_tank(tank) -> list[Constraint]:
    """The constraints of a problem's ``tank:`` (:class:`~fishocp.model.parts.TankSpec`; None: none):
    its walls (X min, X max, Y min, Y max), then its obstacles, then its keep-out zones."""
    if tank is None:
        return []
    x0, x1, y0, y1 = tank.allowed
    walls = [Wall(0, "min", x0), Wall(0, "max", x1), Wall(1, "min", y0), Wall(1, "max", y1)]
    return walls + [CircularObstacle(tuple(c), float(r), tank.inset, i)
                    for i, (c, r) in enumerate(tank.obstacles)] + \
        [PolygonKeepOut(tuple(tuple(v) for v in poly), tank.inset, i)
         for i, poly in enumerate(tank.keep_out)]


def violations(tank, t, X, Y) -> list[dict]:
    """Every constraint of ``tank`` (walls, obstacles) the points (X, Y) at ``t`` break."""
    return [v for c in of_tank(tank) for v in c.violations(t, X, Y)]
