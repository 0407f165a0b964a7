"""How the collocation NLP holds the tail law: one class per kind of law, the extension point
for a new one (CONTRIBUTING.md: a tail law).

A :class:`TailParametrisation` says, for the transcription (:class:`fishocp.transcribe.ocp.Transcription`)
of a problem whose ``tail.law`` it serves:

* **the NLP's variables**: the B-splines among them (:attr:`spline_names`, their breakpoints
  :meth:`knots`) and whether the four sinusoid parameters [θ0, A, f, φ] are free
  (:meth:`sinusoid_bounds`), the bounds of the splines' coefficients (:meth:`coef_bounds`);
  how a start's values become them (:meth:`join`) and what is held exactly (:meth:`hold`);
  how a tail law becomes them for a guess (:meth:`coefs_of`);
* **θ, θ̇, θ̈** as expressions of those variables (:meth:`rows`), which the model's equations
  (17)-(18) and (26) take at every collocation point;
* **the limits**: where the stall, rate and acceleration limits are stated
  (:meth:`limit_points`) and their rows (:meth:`limit_rows`);
* **the objective's own term** (:meth:`regularisation`, none by default);
* **the law** of a solution (:meth:`law`, a :class:`fishocp.model.tail.TailLaw`, whose
  ``describe()`` and the tail module's serialisation are the description and the file form);
* **the search and its guesses**: its one-line kind (:meth:`text`), which stroke parameters the
  further starts may vary (:meth:`start_freedom`), a first stage a start is solved with
  (:meth:`first_stage`), the solution's stroke (:meth:`stroke`), and the coefficients of the
  path-following guess, of a warm start from another law and of a longer horizon
  (:meth:`guess_coefs`, :meth:`fit_coefs`, :meth:`extend_coefs`).

:func:`parametrisation` picks the class for a problem from :data:`PARAMETRISATIONS`: the
free B-spline, the constant sinusoid (6), and (6) with a varying offset and/or amplitude.
"""
from __future__ import annotations

import math

import casadi as ca
import numpy as np

from fishocp.model.parts import FREE, ROUND_EPS, VARYING
from fishocp.model.tail import (ModulatedSinusoid, PiecewiseCubic, Sinusoid, bernstein_points,
                   bspline_design, bspline_fit, fade_in, modulated_expr)

SIN_PARAMS = ("offset", "amplitude", "frequency", "phase")
VARYING_ROWS = {"offset": 0, "amplitude": 3}   # rows of the envelope (θ0, θ0', θ0'', A, A', A'')
#: weight of the free tail's jerk in the objective (in tolerance² units per (jerk scale)²)
REG_WEIGHT = 1e-6
#: weight of the free tail's content above ``tail.bandwidth_hz`` in the objective (in tolerance²
#: units per (deg)² of its mean square): 1 deg RMS above the band costs as much as a plan at the
#: tolerance all along.  The certificate holds the servo file to at most
#: :data:`~fishocp.model.parts.BAND_ENERGY_MAX` of its energy above the band.
BAND_WEIGHT = 1.0
#: the high-pass that measures it: a Kaiser FIR (β 6) of :data:`BAND_WINDOW_S` on samples every
#: :data:`BAND_SAMPLE_S`: its power gain is 0.01 at 0.25 Hz below the band, 0.25 at the band,
#: 0.82 at 0.25 Hz above and 1 from 0.5 Hz above (a 2 Hz band; 20 Hz samples)
BAND_WINDOW_S, BAND_SAMPLE_S, BAND_KAISER_BETA = 4.0, 0.05, 6.0
#: weight of a varying offset's or amplitude's curvature in the objective (in tolerance² units
#: per (half the stall range per knot spacing squared)², integrated): 1e-4 moved a varying
#: offset recovered from its own simulated track by 0.2 deg, 1e-5 keeps it within 0.2 deg and
#: still holds the 50 s S-curve's last stroke inside the rest's amplitudes
ENVELOPE_REG_WEIGHT = 1e-5
#: the knot intervals at the end (2 s each by default) whose curvature it weighs
ENVELOPE_REG_PIECES = 2
#: longest piece on which the Bernstein bound of a tail limit is stated [s] (each knot interval
#: is split into at least two): 0.05 s pieces for the free tail's 0.1 s knots.
BERNSTEIN_PIECE_S = 0.25


def _to_dm(S) -> ca.DM:
    """A scipy sparse matrix as a CasADi sparse DM."""
    S = S.tocsc()
    S.sort_indices()
    sp = ca.Sparsity(S.shape[0], S.shape[1], S.indptr.tolist(), S.indices.tolist())
    return ca.DM(sp, S.data.tolist())


def spline_rows(Q, t, knots):
    """(θ, θ̇, θ̈) of the B-spline of coefficients ``Q`` on ``knots`` at times ``t`` as a
    3 × len(t) expression."""
    return ca.vertcat(*[(_to_dm(bspline_design(knots, np.asarray(t, float), nu)) @ Q).T
                        for nu in range(3)])


def spline_limit_rows(th, bounds) -> list:
    """The limit rows of a spline's (θ, θ̇, θ̈) expression ``th``: a list of (row, lower,
    upper, problem key); ``bounds`` the NLP's (stall lower, stall upper, rate or None,
    acceleration or None)."""
    lo, hi, r, a = bounds
    out = [(th[0, :], lo, hi, "tail.stall_deg")]
    if r is not None:
        out.append((th[1, :], -r, r, "tail.max_rate_deg_s"))
    if a is not None:
        out.append((th[2, :], -a, a, "tail.max_accel_deg_s2"))
    return out


class TailParametrisation:
    """The protocol (module docstring); the defaults are a law without B-splines."""

    #: the B-splines among the NLP's variables, by name
    spline_names: tuple = ()
    #: whether the law's last stroke is free to differ from the others (a B-spline's last
    #: coefficients): then its plan is scored past the horizon (``method.tail_out_s``); a
    #: constant sinusoid's last stroke is every stroke, and its plan needs none
    free_end: bool = True

    @staticmethod
    def matches(law) -> bool:
        """Whether this class serves the problem's ``tail.law`` (a :class:`~fishocp.model.parts.LawSpec`)."""
        raise NotImplementedError

    def knots(self, ocp) -> np.ndarray:
        """Breakpoints [s] of the B-splines (none without one)."""
        return np.zeros(0)

    def sinusoid_bounds(self, tr):
        """Bounds of [θ0, A, f, φ] (all 0: not variables)."""
        return np.zeros(4), np.zeros(4)

    def hold(self, tr, coefs: dict) -> dict:
        """The B-spline coefficients [rad] with what the problem holds set exactly."""
        return coefs

    def coef_bounds(self, tr, name: str, lo, hi):
        """The bounds [rad] of the B-spline ``name``'s coefficients (``lo``, ``hi``: its
        range's), with what the problem holds fixed."""
        return lo, hi

    def join(self, tr, p, coefs: dict | None):
        """A start's sinusoid parameters ``p`` and coefficients -> (the NLP's p, the
        coefficient vectors in :attr:`spline_names` order)."""
        return np.array(p, float), []

    def coefs_of(self, tr, law, fade: bool = True) -> dict:
        """The B-spline coefficients [rad] closest to the tail law ``law`` (a guess)."""
        return {}

    def rows(self, tr, P, Q, t):
        """(θ, θ̇, θ̈) at times ``t`` (3 × len(t) expressions of the variables P, Q, SI)."""
        raise NotImplementedError

    def limit_points(self, tr):
        """The times where the limits are stated and the map from the limited quantities
        there to what is bounded (None: the values themselves)."""
        raise NotImplementedError

    def limit_rows(self, tr, P, Q, t, bounds) -> list:
        """The limits at ``t``: a list of (row, lower, upper, problem key)."""
        raise NotImplementedError

    def regularisation(self, tr, Q, span: float):
        """This law's term of the objective (0: none)."""
        return ca.MX(0)

    def law(self, tr, p, coefs: dict):
        """The tail law of sinusoid parameters ``p`` and coefficients [rad]."""
        raise NotImplementedError

    def summary(self, tr, w, t_scored) -> dict:
        """The solution ``w``'s law in its file form (summary.json's ``tail.law``, which
        :func:`fishocp.model.tail.law_from_dict` reads back); ``t_scored`` [s] the times it is
        scored at (a varying parameter's range)."""
        raise NotImplementedError

    # ------------------------------------------------------------- the search and its guesses
    def text(self, ocp) -> str:
        """What the law is, for the search's progress lines ("sinusoid, varying offset")."""
        return "sinusoid, varying " + " and ".join(ocp.varying) if ocp.varying else "sinusoid"

    def start_freedom(self, ocp) -> dict:
        """Which of the stroke's offset, amplitude, frequency and phase the search's further
        starts may try other values of (:meth:`fishocp.search.feasibility.Search.start_plan`): those
        the problem leaves free (or varying)."""
        return {n: getattr(ocp.law, n) in (FREE, VARYING) for n in SIN_PARAMS}

    def first_stage(self, ocp, frequency_hz: float):
        """The law a start is solved with first, its optimum then this law's guess (a
        :class:`~fishocp.model.parts.LawSpec`); None: a start is solved with this law directly."""
        return None

    def stroke(self, tr, w):
        """The solution's sinusoid parameters [θ0, A, f, φ] (rad, Hz) where the law has them
        (the active list's parameter bounds, the cross-check's frequency and phase), else
        None."""
        return tr.split(w)[1]

    #: the guess's coefficients are the steering feed-forward of the path
    #: (:func:`fishocp.transcribe.guess.steering_guess`) instead of :meth:`guess_coefs`
    steered = False

    def guess_coefs(self, tr, p) -> dict | None:
        """The B-spline coefficients of the path-following guess whose stroke is ``p``
        [θ0, A, f, φ] (None: the stroke itself, :meth:`join`)."""
        return None

    def guess_from_law(self, tr, w, p, law) -> tuple:
        """(stroke, coefficients) of the guess ``w`` (its stroke ``p``) with the tail law
        ``law`` instead of its own tail (:func:`fishocp.transcribe.guess.from_tail`); by default the
        guess's own."""
        return p, None

    def fit_coefs(self, tr, law) -> dict:
        """A warm start's coefficients when the old solution's splines are not this law's: the
        old tail law ``law`` fitted ({}: the stroke alone)."""
        return {}

    def extend_coefs(self, tr, law, t_end: float, guess_law) -> dict:
        """A longer horizon's coefficients: the old law ``law`` up to ``t_end`` [s], the
        guess's law ``guess_law`` after it ({}: the stroke alone)."""
        return {}

    @staticmethod
    def runup_summary(tr, w) -> dict | None:
        """A sinusoid law's run-up tail: its own B-spline from rest, joined C² to the law."""
        if not tr.ocp.runup_spline:
            return None
        return {"t_end_s": tr.ocp.runup, "knots_s": tr.runup_knots.tolist(),
                "coefficients_deg": np.degrees(tr.runup_coefs(w)).tolist(),
                "representation": "C2 cubic B-spline (clamped) from rest"}


def above_band(tr):
    """The free tail's content above ``tail.bandwidth_hz`` as a linear map of its B-spline
    coefficients (sparse, samples × coefficients; None without a band): θ sampled every
    :data:`BAND_SAMPLE_S` over the servo's span (from t = 0, or the grid's start, to the
    grid's end; at rest before a start at rest), high-passed by the FIR of
    :data:`BAND_WINDOW_S` (whole windows only)."""
    from scipy import sparse
    from scipy.signal import firwin

    ocp = tr.ocp
    if ocp.bandwidth is None:
        return None
    fs = 1.0 / BAND_SAMPLE_S
    if ocp.bandwidth >= 0.45 * fs:           # the samples cannot tell it: nothing to keep
        return None
    k = tr.knots
    t0, t1 = max(float(k[0]), 0.0), float(k[-1])
    ts = np.arange(t0, t1 + ROUND_EPS, BAND_SAMPLE_S)
    taps = 2 * int(round(0.5 * BAND_WINDOW_S * fs)) + 1
    B = bspline_design(k, ts, 0)
    if ocp.rest_start and t0 <= ROUND_EPS:   # at rest before the start: θ = 0 there
        B = sparse.vstack([sparse.csr_matrix((taps - 1, B.shape[1])), B])
    n_out = B.shape[0] - taps + 1
    if n_out < 1:
        return None
    h = firwin(taps, ocp.bandwidth, window=("kaiser", BAND_KAISER_BETA), pass_zero=False, fs=fs)
    HP = sparse.diags(list(h), list(range(taps)), shape=(n_out, B.shape[0]))
    return (HP @ B).tocsc()


class FreeSpline(TailParametrisation):
    """``tail.law.type: free``: θ(t) itself a C² cubic B-spline, breakpoints every
    ``knot_spacing`` (anchored at t = 0, independent of the state grid, so that servo frames
    at a rate whose period divides the spacing reproduce it exactly), its limits on the
    Bernstein coefficients of every piece, its jerk lightly penalised."""

    spline_names = ("theta",)

    @staticmethod
    def matches(law) -> bool:
        return law.type == "free"

    def knots(self, ocp) -> np.ndarray:
        t0, H, s = -ocp.lead_in, ocp.grid_end, ocp.knot_spacing
        k0 = math.floor(t0 / s + ROUND_EPS)
        k1 = max(math.ceil(H / s - ROUND_EPS), k0 + 1)
        return s * np.arange(k0, k1 + 1)

    def hold(self, tr, coefs):
        if tr.ocp.rest_start:                            # θ = θ̇ = θ̈ = 0 at the start: exactly
            coefs["theta"][:3] = 0.0
        return coefs

    def coef_bounds(self, tr, name, lo, hi):
        if tr.ocp.rest_start:                            # θ = θ̇ = θ̈ = 0 at the start
            lo[:3] = hi[:3] = 0.0
        return lo, hi

    def join(self, tr, p, coefs):
        return np.zeros(4), [np.asarray((coefs or {})["theta"], float)]

    def coefs_of(self, tr, law, fade: bool = True) -> dict:
        """Least squares, four samples per knot interval; from rest (the first three
        coefficients 0) when the problem starts at rest, ``law`` then faded in over the
        run-up (``fade``)."""
        ocp = tr.ocp
        t = bernstein_points(tr.knots, BERNSTEIN_PIECE_S)[0]
        th = law.theta(t)
        if ocp.rest_start and fade:
            th = th * fade_in(t, ocp.runup or ocp.knot_spacing * 10)
        c = bspline_fit(tr.knots, t, th)
        if ocp.rest_start:
            c[:3] = 0.0
        return {"theta": c}

    def rows(self, tr, P, Q, t):
        return spline_rows(Q, t, tr.knots)

    def limit_points(self, tr):
        tb, H = bernstein_points(tr.knots, BERNSTEIN_PIECE_S)
        return tb, _to_dm(H)

    def limit_rows(self, tr, P, Q, t, bounds):
        return spline_limit_rows(self.rows(tr, P, Q, t), bounds)

    def regularisation(self, tr, Q, span):
        """The jerk, constant on each knot interval; and the content above the band
        (:func:`above_band`), in the objective with :data:`BAND_WEIGHT`."""
        k = tr.knots
        mid = 0.5 * (k[1:] + k[:-1])
        jerk = _to_dm(bspline_design(k, mid, 3)) @ Q / tr.ocp.scales["jerk"]
        reg = REG_WEIGHT * ca.sum1(ca.DM(np.diff(k)) * jerk ** 2) / span
        M = above_band(tr)
        if M is None:
            return reg
        hp = _to_dm(M) @ Q / math.radians(1.0)
        return reg + BAND_WEIGHT * ca.sumsqr(hp) / M.shape[0]

    def law(self, tr, p, coefs):
        return PiecewiseCubic.from_bspline(tr.knots, coefs["theta"], "collocation")

    def text(self, ocp) -> str:
        return f"free (breakpoints every {ocp.knot_spacing:g} s)"

    def start_freedom(self, ocp) -> dict:
        """All four: a start is any stroke, at any frequency the limits leave."""
        return dict.fromkeys(SIN_PARAMS, True)

    def first_stage(self, ocp, frequency_hz):
        """The sinusoid (6) with offset, amplitude and phase free at ``frequency_hz``."""
        from fishocp.model.parts import LawSpec

        return LawSpec("sinusoid", FREE, FREE, frequency_hz, FREE)

    def stroke(self, tr, w):
        return None

    def guess_coefs(self, tr, p):
        return {"theta": tr.fit_theta(Sinusoid(*p))}

    def guess_from_law(self, tr, w, p, law):
        """The B-spline fitted to ``law``."""
        return p, {"theta": tr.fit_theta(law, fade=False)}

    def fit_coefs(self, tr, law):
        return {"theta": tr.fit_theta(law, fade=False)}

    def extend_coefs(self, tr, law, t_end, guess_law):
        from fishocp.model.tail import Joined

        return {"theta": tr.fit_theta(Joined(law, guess_law, t_end), fade=False)}

    def summary(self, tr, w, t_scored):
        law = tr.tail_law(w)
        return {"type": "free", "representation": "C2 cubic B-spline (clamped), jerk constant "
                "between breakpoints", "knot_spacing_s": tr.ocp.knot_spacing,
                "knots_s": tr.knots.tolist(),
                "coefficients_deg": np.degrees(tr.spline_coefs(w)["theta"]).tolist(),
                "breakpoints": int(len(law.breakpoints))}


class ConstantSinusoid(TailParametrisation):
    """``tail.law.type: sinusoid`` with constant parameters: (6), each parameter given or free
    (a variable within its physical range); its limits exact, stated once."""

    free_end = False

    @staticmethod
    def matches(law) -> bool:
        return law.type == "sinusoid" and not law.varying

    def guess_from_law(self, tr, w, p, law):
        """The offset, amplitude and phase the law leaves free, fitted to ``law`` by least
        squares at the stroke's frequency over the scored times, kept inside the stall
        bounds; a varying one constant at its fit."""
        ocp = tr.ocp
        p = np.array(p, float)
        t = np.linspace(ocp.score_from, ocp.horizon, 2000)
        f = p[2]
        M = np.column_stack([np.ones_like(t), np.sin(2 * math.pi * f * t),
                             np.cos(2 * math.pi * f * t)])
        c = np.linalg.lstsq(M, law.theta(t), rcond=None)[0]
        fit = {"offset": c[0], "amplitude": float(np.hypot(c[1], c[2])),
               "phase": float(math.atan2(c[2], c[1]))}
        lo, hi = ocp.stall
        for i, name in enumerate(SIN_PARAMS):
            if name in fit and getattr(ocp.law, name) in (FREE, VARYING):
                p[i] = fit[name]
        p[1] = min(p[1], 0.5 * (hi - lo))
        p[0] = float(np.clip(p[0], lo + p[1], hi - p[1]))
        coefs = {}
        if self.spline_names:
            coefs.update(tr.spline_coefs(w))
            for n in self.spline_names:
                coefs[n] = np.full(tr.n_coef, p[SIN_PARAMS.index(n)])
        return p, coefs

    def sinusoid_bounds(self, tr):
        lo, hi = np.zeros(4), np.zeros(4)
        for i, name in enumerate(SIN_PARAMS):
            if name in tr.varying:
                continue                  # its spline holds it
            v = getattr(tr.ocp.law, name)
            lo[i], hi[i] = tr.parameter_ranges[name] if v == FREE else (v, v)
        return lo, hi

    def rows(self, tr, P, Q, t):
        E = self.envelope(tr, P, Q, t)
        th, thd, thdd = modulated_expr(ca.DM(np.asarray(t, float)).T,
                                       [E[i, :] for i in range(6)], P[2], P[3])
        return ca.vertcat(th, thd, thdd)

    def envelope(self, tr, P, Q, t):
        """(θ0, θ0', θ0'', A, A', A'') at times ``t`` as a 6 × len(t) expression of the
        sinusoid parameters P and the B-spline coefficients Q (both SI)."""
        varying = tr.varying
        B = tr.spline_basis(np.asarray(t, float)) if varying else None
        rows, nc = [], tr.n_coef
        for n in VARYING_ROWS:
            if n in varying:
                i = varying.index(n)
                q = Q[i * nc:(i + 1) * nc]
                rows += [(B[k] @ q).T for k in range(3)]
            else:
                rows += [ca.repmat(P[SIN_PARAMS.index(n)], 1, len(t)),
                         ca.MX(1, len(t)), ca.MX(1, len(t))]
        return ca.vertcat(*rows)

    @staticmethod
    def envelope_limits(varying, E, f):
        """The sinusoid's limits as expressions of its envelope E (6 × n, symbolic or numeric)
        and frequency f [Hz]: {'stall_max', 'stall_min', 'amplitude', 'rate', 'accel'}, each a
        list of rows (the largest value of each limited quantity is the largest of its rows).
        Exact for (6); for varying parameters an upper bound from every sign combination of
        their derivatives."""
        w = 2 * math.pi * f
        d1 = [E[1, :]] if "offset" in varying else []
        d2 = [E[2, :]] if "offset" in varying else []
        if "amplitude" in varying:
            d1 = d1 + [E[4, :]]
            d2 = d2 + [E[5, :], 2 * w * E[4, :]]

        def combos(terms, base):
            out = [base]
            for term in terms:
                out = [o + sgn * term for o in out for sgn in (1, -1)]
            return out
        return {"stall_max": [E[0, :] + E[3, :]], "stall_min": [E[0, :] - E[3, :]],
                "amplitude": [E[3, :]],
                "rate": combos(d1, E[3, :] * w), "accel": combos(d2, E[3, :] * w ** 2)}

    def limit_points(self, tr):
        return np.zeros(1), None

    def limit_rows(self, tr, P, Q, t, bounds):
        lo, hi, r, a = bounds
        lim = self.envelope_limits(tr.varying, self.envelope(tr, P, Q, t), P[2])
        rows = {"stall_max": (-np.inf, hi, "tail.stall_deg (max)"),
                "stall_min": (lo, np.inf, "tail.stall_deg (min)"),
                "rate": (-np.inf, r, "tail.max_rate_deg_s"),
                "accel": (-np.inf, a, "tail.max_accel_deg_s2")}
        if "amplitude" in tr.varying:
            rows["amplitude"] = (0.0, np.inf, "tail.law.amplitude_deg >= 0")
        out = []
        for key, (lo_k, hi_k, name) in rows.items():
            if hi_k is not None:
                out += [(row, lo_k, hi_k, name) for row in lim[key]]
        return out

    def law(self, tr, p, coefs):
        return Sinusoid(*p)

    def summary(self, tr, w, t_scored):
        p = tr.split(w)[1]
        law = tr.ocp.law
        out = {"type": "sinusoid", "offset_deg": math.degrees(p[0]),
               "amplitude_deg": math.degrees(p[1]), "frequency_hz": float(p[2]),
               "phase_deg": math.degrees(p[3]),
               "free": [n for n in SIN_PARAMS if getattr(law, n) == FREE]}
        runup = self.runup_summary(tr, w)
        if runup is not None:
            out["runup"] = runup
        return out


class VaryingSinusoid(ConstantSinusoid):
    """``tail.law.type: sinusoid`` with ``offset_deg`` and/or ``amplitude_deg: varying``: (6)
    whose varying parameters are C² cubic B-splines in time (every ``knot_spacing`` s over the
    grid, after a run-up), the others as for the constant sinusoid; its limits bounded from
    the envelope on the Bernstein coefficients of every piece."""

    free_end = True

    @staticmethod
    def matches(law) -> bool:
        return law.type == "sinusoid" and bool(law.varying)

    @property
    def spline_names(self):
        return self._names

    def __init__(self, varying=("offset", "amplitude")):
        self._names = tuple(varying)

    def knots(self, ocp) -> np.ndarray:
        t0, H = -ocp.lead_in, ocp.grid_end
        t0 = max(t0, ocp.runup) if ocp.runup_spline else t0       # the law starts after a run-up
        nk = max(2, math.ceil((H - t0) / ocp.law.knot_spacing - ROUND_EPS) + 1)
        return np.linspace(t0, H, nk)

    def join(self, tr, p, coefs):
        p = np.array(p, float)
        q = []
        for n in self.spline_names:
            i = SIN_PARAMS.index(n)
            q.append(np.broadcast_to((coefs or {}).get(n, p[i]), (tr.n_coef,)))
            p[i] = 0.0                          # unused: the spline holds it
        return p, q

    def limit_points(self, tr):
        tb, H = bernstein_points(tr.knots, BERNSTEIN_PIECE_S)
        return tb, _to_dm(H)

    #: its guess's coefficients are the steering feed-forward
    #: (:func:`fishocp.transcribe.guess.steering_guess`), not :meth:`guess_coefs`
    steered = True

    def extend_coefs(self, tr, law, t_end, guess_law):
        """The old envelope up to its end, the guess's (its steering feed-forward) after
        it, fitted to the splines."""
        k = tr.knots
        env = np.where(k[None, :] <= t_end, law.envelope(np.minimum(k, t_end)),
                       guess_law.envelope(k))
        B = np.array(tr.spline_basis(k)[0])
        rng = tr.parameter_ranges
        return {n: np.clip(np.linalg.lstsq(B, env[VARYING_ROWS[n]], rcond=None)[0], *rng[n])
                for n in self.spline_names}

    def regularisation(self, tr, Q, span):
        """The varying parameters' curvature on the last :data:`ENVELOPE_REG_PIECES` knot
        intervals, lightly: where the deviation does not decide a coefficient (the last ones,
        whose strokes move the fish after the horizon) the spline goes on as it was instead of
        anywhere (an amplitude that collapses or swells in the last stroke); elsewhere the
        deviation decides, and a penalty there would only slow the steering (onto the path
        after a run-up).  In units of half the stall range per knot spacing squared."""
        k = tr.knots
        half = 0.5 * (tr.ocp.stall[1] - tr.ocp.stall[0])
        scale = half / tr.ocp.law.knot_spacing ** 2
        mid = 0.5 * (k[1:] + k[:-1])[-ENVELOPE_REG_PIECES:]
        D2 = _to_dm(bspline_design(k, mid, 2))
        nc, total = tr.n_coef, 0
        for i in range(len(self.spline_names)):
            curv = D2 @ Q[i * nc:(i + 1) * nc] / scale
            total = total + ca.sum1(ca.DM(np.diff(k)[-ENVELOPE_REG_PIECES:]) * curv ** 2)
        return ENVELOPE_REG_WEIGHT * total / span

    def law(self, tr, p, coefs):
        full = {n: coefs.get(n, np.full(tr.n_coef, p[i])) for i, n in
                enumerate(SIN_PARAMS[:2])}
        return ModulatedSinusoid(tr.knots, full["offset"], full["amplitude"], p[2], p[3])

    def summary(self, tr, w, t_scored):
        """The constant sinusoid's, with each varying parameter's spline: its coefficients,
        its values at the breakpoints, its mean and range over the scored times."""
        out = super().summary(tr, w, t_scored)
        out["varying"] = list(tr.varying)
        out["knots_s"] = tr.knots.tolist()
        law = tr.tail_law(w)
        env, at_knots = law.envelope(t_scored), law.envelope(tr.knots)
        for name, q in tr.spline_coefs(w).items():
            row = np.degrees(env[VARYING_ROWS[name]])
            out[f"{name}_deg"] = float(np.mean(row))
            out[f"{name}_range_deg"] = [float(row.min()), float(row.max())]
            out[f"{name}_at_knots_deg"] = np.degrees(at_knots[VARYING_ROWS[name]]).tolist()
            out[f"{name}_coefficients_deg"] = np.degrees(q).tolist()
        return out


#: the parametrisations, tried in order by :func:`parametrisation` (a new law: add its class)
PARAMETRISATIONS = [FreeSpline, ConstantSinusoid, VaryingSinusoid]


def parametrisation(ocp) -> TailParametrisation:
    """The parametrisation of the problem ``ocp``'s tail law."""
    return law_parametrisation(ocp.law)


def law_parametrisation(law) -> TailParametrisation:
    """The parametrisation of the tail law ``law`` (a :class:`~fishocp.model.parts.LawSpec`)."""
    for cls in PARAMETRISATIONS:
        if cls.matches(law):
            return cls(law.varying) if cls is VaryingSinusoid else cls()
    raise ValueError(f"no NLP parametrisation of a {law.type!r} tail law (solve takes "
                     f"{', '.join(c.__name__ for c in PARAMETRISATIONS)})")
