"""``tail.bandwidth_hz``: the highest stroke frequency a plan may use (the model was validated at
a 1 Hz stroke, Fig. 3).  The measure of a servo file's energy above the band against an analytic
spectrum and a second implementation; the free tail's high-pass in the NLP against the
frequencies it must pass and stop; the certificate that refuses a plan above the band; the input
that asks for a sinusoid above it."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import periodogram

from fishocp.model.fish import FishModel
from fishocp.model.parts import BAND_ENERGY_MAX, VALIDATED_BAND_HZ, LawSpec
from fishocp.model.paths import Circle
from fishocp.model.params import FishParams
from fishocp.model.servo import energy_above
from fishocp.model.tail import Sinusoid
from fishocp.search.certificate import certify
from fishocp.sim.simulate import simulate
from fishocp.transcribe.grids import Grid
from fishocp.transcribe.ocp import Transcription
from fishocp.transcribe.ocpproblem import OcpProblem
from fishocp.transcribe.tailparam import above_band


def _independent(t, x, band):
    """The same fraction by scipy's periodogram (a second implementation)."""
    f, p = periodogram(x, fs=1.0 / (t[1] - t[0]), window="boxcar", detrend="constant")
    return p[f > band].sum() / p[1:].sum()


def test_the_energy_above_the_band_is_the_spectrum_s():
    # whole periods at 50 Hz: every component on a bin, so the fraction is exact:
    # a 1 Hz stroke of 1 and a 5 Hz ripple of 0.2 put 0.04 / 1.04 of the energy above 2 Hz
    t = np.arange(0, 10, 0.02)
    x = 0.3 + np.sin(2 * np.pi * t) + 0.2 * np.sin(2 * np.pi * 5 * t + 0.4)
    assert energy_above(t, x, 2.0) == pytest.approx(0.04 / 1.04, rel=1e-9)
    assert energy_above(t, x, 6.0) == pytest.approx(0.0, abs=1e-20)
    # off the bins (leakage), as a second implementation computes it
    t = np.arange(0, 7.33, 0.01)
    x = np.sin(2 * np.pi * 1.3 * t) ** 3 + 0.05 * np.cos(2 * np.pi * 3.7 * t)
    assert energy_above(t, x, 2.0) == pytest.approx(_independent(t, x, 2.0), rel=1e-9)
    assert energy_above(t, np.full_like(t, 0.2), 2.0) == 0.0


def _free(band, spacing):
    s = math.radians(30)
    ocp = OcpProblem(FishModel(), 12.0, Circle((0, 0), 0.3413, 0.0206, 1, -math.pi / 2), 0.01,
                     "free", (-s, s), math.radians(200), None, LawSpec("free"),
                     knot_spacing=spacing, bandwidth=band)
    return Transcription(ocp, Grid(120))


@pytest.mark.parametrize("f_hz, gain", [(1.0, 0.0), (1.5, 0.0), (3.0, 1.0), (4.0, 1.0)])
def test_the_nlps_high_pass_passes_what_lies_above_the_band_only(f_hz, gain):
    """The mean square of the map's output, against the sinusoid's a²/2 times the filter's
    power gain: 0 well below the band (1 and 1.5 Hz, 1e-4 of it: the Kaiser filter's stopband
    and the spline's fit), 1 well above it (3 and 4 Hz, within 2 %: the spline's fit of a 4 Hz
    sinusoid on 0.04 s breakpoints)."""
    tr = _free(2.0, 0.04)
    a = math.radians(10)
    c = tr.param.fit_coefs(tr, Sinusoid(0.1, a, f_hz))["theta"]
    ms = float(np.mean((above_band(tr) @ c) ** 2)) / (a ** 2 / 2)
    assert ms == pytest.approx(gain, abs=1e-4 if gain == 0 else 0.02)


def test_no_band_no_penalty():
    assert above_band(_free(None, 0.1)) is None


def test_a_plan_above_the_band_is_not_certified():
    """The same plan, the fish's own simulation of a 3 Hz stroke as the path: certified with a
    4 Hz band, refused with the default 2 Hz band, and the violation says by how much."""
    law = Sinusoid(0.0, math.radians(10), 3.0)
    t = np.linspace(0, 4, 401)
    sim = simulate(FishModel(), law, np.zeros(6), t)
    desired = type("D", (), {"X": sim.x[:, 0], "Y": sim.x[:, 1]})
    kw = dict(tolerance=0.01, stall=(-0.6, 0.6), max_rate=None, max_accel=None, rate_hz=50.0)
    wide = certify(FishParams(), law, np.zeros(6), desired, t, bandwidth=4.0, **kw)
    assert wide.ok and wide.energy_above_band < BAND_ENERGY_MAX
    narrow = certify(FishParams(), law, np.zeros(6), desired, t,
                     bandwidth=VALIDATED_BAND_HZ, **kw)
    assert not narrow.ok and narrow.within_tolerance
    assert narrow.energy_above_band > 0.9
    assert any("tail.bandwidth_hz" in v for v in narrow.violations)
    assert narrow.summary()["energy_above_band"]["fraction"] == narrow.energy_above_band


def test_the_papers_stroke_is_inside_the_validated_range_and_a_faster_one_is_not():
    """The validated stroke itself (Fig. 3: -9.5 deg, 15.5 deg, 1 Hz, C_D 2.074), simulated
    from rest over whole periods: no energy above 2 Hz, its peak is the validated 25 deg, and its
    progression speed is the validated one (it overshoots the steady circle's 0.0206 m/s,
    results/paper_fig3, by at most 20 %).  The same stroke at 3 Hz lies outside, on the band and on the speed."""
    from fishocp.search.validity import model_range

    t = np.arange(0, 40.0 + 1e-9, 0.02)
    params = FishParams(C_D=2.074)
    out = {}
    for f_hz in (1.0, 3.0):
        law = Sinusoid(math.radians(-9.5), math.radians(15.5), f_hz)
        sim = simulate(FishModel(params), law, np.zeros(6), t)
        desired = type("D", (), {"X": sim.x[:, 0], "Y": sim.x[:, 1]})
        cert = certify(params, law, np.zeros(6), desired, t, tolerance=0.01,
                       stall=(-0.6, 0.6), max_rate=None, max_accel=None, rate_hz=50.0)
        out[f_hz] = model_range(cert, {"t": t, "x": sim.x})
    paper, fast = out[1.0]["path"], out[3.0]["path"]
    assert out[1.0]["runup"] is None
    # the frames run to the first at or after the horizon: one past whole periods, a leak of
    # 2e-5, against the certificate's 1e-2
    assert paper["energy_above_validated_band"] < 1e-2 * BAND_ENERGY_MAX
    assert paper["dominant_frequency_hz"] == pytest.approx(1.0, abs=1 / 40)   # a bin
    assert 24.9 <= paper["peak_deg"] <= 25.0     # the frames sample near the peaks
    # the validated speed is this stroke's, measured the same way: above the steady 0.0206
    assert paper["max_progression_speed_m_s"] == pytest.approx(
        out[1.0]["validated"]["speed_m_s"], rel=1e-6)
    assert 0.0206 <= out[1.0]["validated"]["speed_m_s"] <= 1.2 * 0.0206
    assert out[1.0]["inside"] and out[1.0]["outside"] == []
    assert fast["dominant_frequency_hz"] == pytest.approx(3.0, abs=1 / 40)
    assert not out[3.0]["inside"]
    assert any("above 2 Hz on the path" in o for o in out[3.0]["outside"])
    assert any("speed" in o for o in out[3.0]["outside"])


def test_the_progression_speed_is_the_speed_along_the_path_not_the_wiggle():
    """A point on a circle (R 0.3413 m at 0.0206 m/s) wiggling 5 mm across it at 1 Hz: the
    displacement over one 1 s period is the chord between two points at the same phase of the
    wiggle, largest on its outer side: 2 (R + 5 mm) sin(v / 2R) / 1 s, to 1e-9 (v to 1.5 %),
    while the point's instantaneous speed is over 1.5 times v."""
    from fishocp.search.validity import progression_speed

    R, v = 0.3413, 0.0206
    t = np.arange(0, 20, 0.01)
    a = v * t / R
    r = R + 0.005 * np.sin(2 * np.pi * t)
    x = np.zeros((len(t), 6))
    x[:, 0], x[:, 1] = r * np.cos(a), r * np.sin(a)
    assert progression_speed(t, x) == pytest.approx(2 * (R + 0.005) * math.sin(v / (2 * R)),
                                                   rel=1e-9)
    inst = np.hypot(*np.gradient(x[:, :2], t, axis=0).T).max()
    assert inst > 1.5 * v
