"""The tail-law protocol (fishocp.transcribe.tailparam): each parametrisation's symbolic θ, θ̇, θ̈ (what
the NLP's equations (17)-(18) and (26) take) are its law's (what the servo executes and the
certificate re-simulates), at random values of the NLP's tail variables; the file form reads
back to the same law; the problem's law picks its class."""
import math

import casadi as ca
import numpy as np
import pytest

from fishocp.model.fish import FishModel
from fishocp.transcribe.ocp import Transcription
from fishocp.transcribe.ocpproblem import OcpProblem
from fishocp.transcribe.grids import Grid
from fishocp.model.paths import Circle
from fishocp.model.parts import FREE, VARYING, LawSpec
from fishocp.model.tail import law_from_dict
from fishocp.transcribe.tailparam import (PARAMETRISATIONS, ConstantSinusoid, FreeSpline, VaryingSinusoid,
                               parametrisation)

LAWS = {
    FreeSpline: LawSpec("free"),
    ConstantSinusoid: LawSpec("sinusoid", FREE, FREE, 1.0, FREE),
    VaryingSinusoid: LawSpec("sinusoid", VARYING, VARYING, 1.0, FREE, knot_spacing=1.0),
}


def transcription(law) -> Transcription:
    s = math.radians(30)
    ocp = OcpProblem(FishModel(), 4.0, Circle((0, 0), 0.3413, 0.0206, 1, -math.pi / 2), 0.01,
                     "free", (-s, s), math.radians(200), None, law, lead_in=1.0)
    return Transcription(ocp, Grid(20))


@pytest.mark.parametrize("cls", list(LAWS))
def test_the_nlps_tail_is_the_laws(cls):
    tr = transcription(LAWS[cls])
    assert isinstance(tr.param, cls) and type(parametrisation(tr.ocp)) is cls
    rng = np.random.default_rng(1)
    lo, hi = tr.sinusoid_bounds()
    p = lo + (hi - lo) * rng.random(4)                      # the free ones within range
    nq = len(tr.param.spline_names) * tr.n_coef
    q = rng.uniform(-0.3, 0.3, nq)
    coefs = {n: q[i * tr.n_coef:(i + 1) * tr.n_coef] for i, n in
             enumerate(tr.param.spline_names)}
    if "amplitude" in coefs:
        coefs["amplitude"] = np.abs(coefs["amplitude"])
        q = np.concatenate([coefs[n] for n in tr.param.spline_names])
    t = np.linspace(-1.0, 4.0, 57)
    rows = ca.Function("rows", [], [tr.param.rows(tr, ca.DM(p), ca.DM(q), t)])()["o0"]
    law = tr.param.law(tr, p, coefs)
    want = np.vstack([law.theta(t), law.theta_dot(t), law.theta_ddot(t)])
    assert np.allclose(np.array(rows), want, atol=1e-12, rtol=1e-12)
    # the NLP's variables hold it: join then read back gives the same law
    w = tr.join(np.zeros((6, tr.npts)), p, coefs)
    back = tr.tail_law(w)
    assert np.allclose(back.theta(t), law.theta(t), atol=1e-12)


@pytest.mark.parametrize("cls", list(LAWS))
def test_the_file_form_reads_back_to_the_same_law(cls):
    tr = transcription(LAWS[cls])
    rng = np.random.default_rng(2)
    lo, hi = tr.sinusoid_bounds()
    p = lo + (hi - lo) * rng.random(4)
    coefs = {n: np.abs(rng.uniform(0.05, 0.3, tr.n_coef)) for n in tr.param.spline_names}
    w = tr.join(np.zeros((6, tr.npts)), p, coefs)
    d = tr.param.summary(tr, w, np.linspace(0, 4, 41))
    t = np.linspace(-1, 4, 101)
    assert np.allclose(law_from_dict(d).theta(t), tr.tail_law(w).theta(t), atol=1e-12)


def test_each_kind_of_law_has_one_parametrisation():
    for law in LAWS.values():
        assert sum(c.matches(law) for c in PARAMETRISATIONS) == 1
    with pytest.raises(ValueError, match="no NLP parametrisation"):
        parametrisation(type("O", (), {"law": LawSpec("table")})())


@pytest.mark.parametrize("cls", list(LAWS))
def test_the_search_and_its_guesses_ask_the_parametrisation(cls):
    """The search's starts and the guesses branch on no kind of law: each class says what a
    start may vary, its first stage, its stroke and its guesses' tail, each checked against
    the law it gives.  The path-following guess's tail is the stroke it was given (a free
    tail: within the B-spline fit of a sinusoid, 4 samples per 0.1 s knot interval, 0.05 deg
    with room); a guess given a sinusoid law has that law (a sinusoid's free offset,
    amplitude and phase recovered by least squares of an exact sinusoid: to rounding)."""
    from fishocp.transcribe.guess import from_tail, path_following_guess
    from fishocp.model.tail import Sinusoid

    tr = transcription(LAWS[cls])
    param = tr.param
    free = param.start_freedom(tr.ocp)
    assert set(free) == {"offset", "amplitude", "frequency", "phase"}
    assert free["frequency"] == (cls is FreeSpline)      # the sinusoids' frequency is 1 Hz
    assert free["offset"] and free["amplitude"] and free["phase"]
    first = param.first_stage(tr.ocp, 1.5)
    if cls is FreeSpline:       # the free tail's first stage: the sinusoid, at the frequency
        assert (first.type, first.frequency, first.offset) == ("sinusoid", 1.5, FREE)
    else:
        assert first is None
    p = np.array([math.radians(-4.0), math.radians(12.0), 1.0, 0.3])
    w = path_following_guess(tr, p)
    t = np.linspace(0.0, 4.0, 401)
    law = tr.tail_law(w)
    if cls is not VaryingSinusoid:                   # a varying one steers on the curvature
        tol = math.radians(0.05) if cls is FreeSpline else 1e-12
        assert np.max(np.abs(law.theta(t) - Sinusoid(*p).theta(t))) < tol
    stroke = param.stroke(tr, w)
    if cls is FreeSpline:
        assert stroke is None
    else:
        assert stroke[2] == p[2] and stroke[3] == pytest.approx(p[3], abs=1e-12)
    target = Sinusoid(math.radians(-6.0), math.radians(14.0), 1.0, -0.7)
    g = tr.tail_law(from_tail(tr, target))
    tol = math.radians(0.05) if cls is FreeSpline else 1e-9
    assert np.max(np.abs(g.theta(t) - target.theta(t))) < tol
