"""The tail-frequency periodogram (analysis.periodogram) against scipy.signal's."""
import math

import numpy as np
from scipy.signal import lombscargle

from fishocp.sim.analysis import fit_sinusoid, periodogram


def test_the_periodogram_is_scipys_floating_mean_lomb_scargle():
    """Unevenly spaced samples of a sinusoid with an offset and noise: the reduction of the
    sum of squares by the best sinusoid at each frequency is twice scipy's unnormalised
    floating-mean Lomb-Scargle power (its definition carries the factor 1/2), to rounding."""
    rng = np.random.default_rng(0)
    t = np.sort(rng.uniform(0.0, 20.0, 700))
    y = 0.3 + 0.2 * np.sin(2 * math.pi * 1.3 * t + 0.4) + rng.normal(0.0, 0.05, t.size)
    f = np.linspace(0.1, 5.0, 500)
    ours = periodogram(t, y, f)
    theirs = lombscargle(t, y, 2 * math.pi * f, floating_mean=True)
    assert np.max(np.abs(ours - 2.0 * theirs)) <= 1e-9 * np.max(ours)


def test_the_fit_finds_the_frequency_of_a_noisy_stroke():
    """y0 + A sin(2π f t + φ) sampled at 100 Hz with 2 % noise: the fit returns f within
    1e-3 Hz (a 20 s record resolves ~1 / (20 s x SNR)), A and y0 within 3 noise standard
    errors."""
    t = np.arange(0.0, 20.0, 0.01)
    rng = np.random.default_rng(1)
    y = -0.17 + 0.27 * np.sin(2 * math.pi * 0.83 * t + 1.1) + rng.normal(0.0, 0.005, t.size)
    r = fit_sinusoid(t, y)
    se = 0.005 / math.sqrt(t.size / 2)
    assert abs(r["frequency_hz"] - 0.83) < 1e-3
    assert abs(r["amplitude"] - 0.27) < 3 * se and abs(r["offset"] + 0.17) < 3 * se
