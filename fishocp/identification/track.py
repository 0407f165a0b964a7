"""A camera track and what identification returns: the track's samples [s, m, rad], its
screening (outliers, noise, clock offset), the tail law shifted by the clock offset, and the
:class:`Identification` result."""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fishocp.errors import ProblemError
from fishocp.model.fish import STATE_NAMES
from fishocp.model.params import FishParams


class ShiftedLaw:
    """A tail law read on a clock ``offset`` [s] ahead: θ(t + offset)."""

    def __init__(self, law, offset: float):
        self.law, self.offset = law, float(offset)
        self.n_u = law.n_u
        self.breakpoints = np.asarray(getattr(law, "breakpoints", np.zeros(0)), float) - offset

    def theta(self, t):
        return self.law.theta(np.asarray(t, float) + self.offset)

    def theta_dot(self, t):
        return self.law.theta_dot(np.asarray(t, float) + self.offset)

    def theta_ddot(self, t):
        return self.law.theta_ddot(np.asarray(t, float) + self.offset)

    def symbolic(self, t, u):
        return self.law.symbolic(t + self.offset, u)

    def u_columns(self, grid):
        return self.law.u_columns(np.asarray(grid, float) + self.offset)


@dataclass
class Track:
    """A tracked centre-of-mass path: ``t`` [s] (the commanded tail's clock), ``X``, ``Y``
    [m]; ``source`` names it."""

    t: np.ndarray
    X: np.ndarray
    Y: np.ndarray
    source: str = "<track>"

    @classmethod
    def read(cls, path) -> "Track":
        """A CSV ``t,X,Y`` as a tracker writes it (any rate, gaps allowed; ``#`` comments);
        NaN, repeated or decreasing t and too few rows are ProblemErrors naming the row."""
        from fishocp.io.csvio import read_table

        path = Path(path)
        cols = read_table(path, key="TRACK", problem_file=path, required=("t", "X", "Y"),
                          optional=("X_dot", "Y_dot", "X_ddot", "Y_ddot",     # path.csv
                                    "psi", "received_s", "t_tank"),  # a live/closed-loop camera.csv
                          min_rows=MIN_SAMPLES)
        return cls(cols["t"], cols["X"], cols["Y"], str(path))


@dataclass
class Identification:
    """What :func:`identify` found.  ``status``: "identified", "not_identifiable" (the
    estimates are reported with the reason), "poor_fit" (the fit leaves residuals far above
    the track's own noise: the model with these estimates does not explain the track), or
    "failed" (Ipopt did not converge, or the fit is not a motion of the model: no estimate is
    a result).  ``outliers``: the track's glitches, left out of the fit.  Estimates, their standard
    deviations and 95 % intervals by name (SI units); ``correlation`` the estimates'
    correlation matrix (order ``names``); ``x0`` the estimated state at the first sample
    [X, Y, ψ, v_cx, v_cy, ω_z]; ``fish`` the whole parameter set with the estimates in."""

    status: str
    message: str
    names: list
    values: dict = field(default_factory=dict)
    outliers: list = field(default_factory=list)   # glitches left out: t, X, Y, how far [m]
    track_noise_m: float | None = None         # the track's own noise, per coordinate [m]
    std: dict = field(default_factory=dict)
    ci95: dict = field(default_factory=dict)
    correlation: np.ndarray | None = None
    x0: np.ndarray | None = None
    x0_std: np.ndarray | None = None
    residual_rms_m: float = math.nan
    collocation_rms_m: float = math.nan       # the same residual on the collocation's states
    iterations: int = 0
    solver_status: str = ""
    fish: FishParams | None = None
    t: np.ndarray | None = None
    fitted: np.ndarray | None = None           # (n, 2): X, Y of the fit at the track times
    residual: np.ndarray | None = None         # (n, 2) fitted - tracked [m]
    at_bounds: list = field(default_factory=list)
    flat_direction: dict | None = None
    nuisance_flat_direction: dict | None = None   # among the initial state only: reported
    clock: dict | None = None                  # the clock offset found (estimated or flagged)

    @property
    def success(self) -> bool:
        return self.status != "failed"

    def to_summary(self) -> dict:
        est = {n: {"value": self.values[n], "std": self.std.get(n),
                   "ci95": self.ci95.get(n), "unit": _unit(n)} for n in self.values}
        return {
            "status": self.status, "message": self.message, "estimates": est,
            "correlation": {"names": self.names,
                            "matrix": None if self.correlation is None
                            else self.correlation.tolist()},
            "covariance_method": "Gauss-Newton at the optimum, scaled by the residual "
                                 "variance; sensitivities by central differences of the CVODES "
                                 "re-simulation; ci95 = value +- 1.96 std (linearised)",
            "initial_state": None if self.x0 is None else dict(zip(
                [f"{n}_{u}" for n, u in zip(STATE_NAMES, ("m", "m", "rad", "m_s", "m_s",
                                                          "rad_s"))], self.x0.tolist())),
            "initial_state_std": None if self.x0_std is None else self.x0_std.tolist(),
            "residual_rms_m": self.residual_rms_m,
            "collocation_residual_rms_m": self.collocation_rms_m,
            "at_bounds": self.at_bounds, "flat_direction": self.flat_direction,
            "nuisance_flat_direction": self.nuisance_flat_direction,
            "clock_offset": self.clock,
            "solver": {"status": self.solver_status, "iterations": self.iterations},
            "samples": None if self.t is None else len(self.t),
            "track_noise_m": self.track_noise_m, "outliers": self.outliers,
        }


def _unit(name: str) -> str:
    if name == CLOCK_OFFSET:
        return "s"
    for f in dataclasses.fields(FishParams):
        if f.name == name:
            return f.metadata["unit"]
    return ""


def check_names(names, where=None) -> list[str]:
    names = [n.strip() for n in names if n.strip()]
    ok = estimable()
    if not names:
        raise ProblemError(where, "--estimate", f"give one or more of {', '.join(ok)}")
    for n in names:
        if n not in ok:
            import difflib
            close = difflib.get_close_matches(n, ok, n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else ""
            raise ProblemError(where, "--estimate", f"{n!r} is not a fish parameter{hint}; "
                               f"allowed: {', '.join(ok)}")
    if len(set(names)) != len(names):
        raise ProblemError(where, "--estimate", f"a parameter is named twice: {', '.join(names)}")
    return names


def screen(track: Track) -> tuple[Track, list, float]:
    """The track without its glitches: (the clean track, the glitches as {t_s, X_m, Y_m,
    off_m}, the track's noise per coordinate [m]).  Each sample's distance from the line
    through its two neighbours (at its time) measures the noise and the motion's curvature;
    the noise is robust (1.4826 x the median distance / sqrt(1.5), exact for white Gaussian
    noise), and a sample farther than :data:`OUTLIER_SIGMAS` noises and
    :data:`OUTLIER_FLOOR_M` is a glitch: the farthest is removed and the rest looked at again.
    More than :data:`MAX_OUTLIER_FRACTION` of glitches is a ProblemError."""
    t, X, Y = (np.asarray(v, float) for v in (track.t, track.X, track.Y))
    keep = np.ones(len(t), bool)
    out = []

    def offsets(idx):
        ti, xi, yi = t[idx], X[idx], Y[idx]
        w = (ti[1:-1] - ti[:-2]) / (ti[2:] - ti[:-2])
        ex = xi[1:-1] - (xi[:-2] + w * (xi[2:] - xi[:-2]))
        ey = yi[1:-1] - (yi[:-2] + w * (yi[2:] - yi[:-2]))
        return np.hypot(ex, ey)

    noise = 0.0
    while True:
        idx = np.flatnonzero(keep)
        if idx.size < MIN_SAMPLES:
            break
        e = offsets(idx)
        # the 2-d distance of white noise sigma per coordinate: sqrt(1.5) sigma per axis,
        # its median sqrt(2 ln 2) sqrt(1.5) sigma (a Rayleigh distribution)
        noise = float(np.median(e)) / (math.sqrt(2 * math.log(2)) * math.sqrt(1.5))
        j = int(np.argmax(e))
        if e[j] <= max(OUTLIER_SIGMAS * math.sqrt(1.5) * noise, OUTLIER_FLOOR_M):
            break
        i = idx[j + 1]
        out.append({"t_s": float(t[i]), "X_m": float(X[i]), "Y_m": float(Y[i]),
                    "off_m": float(e[j])})
        keep[i] = False
        if len(out) > MAX_OUTLIER_FRACTION * len(t):
            raise ProblemError(track.source, "", f"more than {MAX_OUTLIER_FRACTION:.0%} of "
                               f"the track's {len(t)} samples are glitches (the first at t = "
                               f"{out[0]['t_s']:g} s, {out[0]['off_m']:.3g} m off its "
                               "neighbours); clean the track")
    clean = dataclasses.replace(track, t=t[keep], X=X[keep], Y=Y[keep]) if out else track
    return clean, sorted(out, key=lambda o: o["t_s"]), noise


#: fewest track samples: a fit of n_θ unknowns needs many more residuals than unknowns
MIN_SAMPLES = 20
#: a tracked sample is a glitch (named, and left out of the fit) when it lies this many times
#: the track's own noise (robust: from the median) and at least OUTLIER_FLOOR_M away from the
#: line through its neighbours; at most MAX_OUTLIER_FRACTION of a track may be glitches
OUTLIER_SIGMAS = 10.0
OUTLIER_FLOOR_M = 0.005
MAX_OUTLIER_FRACTION = 0.05
#: the name of the clock offset between the track and the tail [s] as an estimate: a sample at
#: track time t was taken when the tail's clock read t + clock_offset_s
CLOCK_OFFSET = "clock_offset_s"


def estimable() -> list[str]:
    """What may be estimated: every field of FishParams, and the clock offset."""
    return [f.name for f in dataclasses.fields(FishParams)] + [CLOCK_OFFSET]
