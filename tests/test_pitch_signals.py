"""cuebench.sim.teacher.pitch_signals: synthetic voiced signals of known f0 and the gross pitch error."""
from __future__ import annotations

import numpy as np
import pytest
from cuebench.models.common.errors import CuebenchError
from cuebench.sim.teacher import pitch_signals as ps


def _spectral_f0(x):
    """Spacing of the harmonic peaks by the autocorrelation of the magnitude spectrum (Hz)."""
    spec = np.abs(np.fft.rfft(x * np.hanning(x.size)))
    freqs = np.fft.rfftfreq(x.size, 1 / ps.SR)
    df = freqs[1]
    ac = np.correlate(spec, spec, "full")[spec.size - 1:]
    lo = int(60 / df)
    return (lo + np.argmax(ac[lo:int(400 / df)])) * df


@pytest.mark.parametrize("gen", [ps.harmonic, ps.glottal])
@pytest.mark.parametrize("f0", [110.0, 220.0])
def test_constant_f0_signals_have_that_harmonic_spacing(gen, f0):
    x = gen(np.full(ps.SR, f0), 30.0, np.random.default_rng(0))
    assert x.shape == (ps.SR,) and np.isfinite(x).all()
    assert abs(_spectral_f0(x) - f0) < 3.0


def test_same_seed_same_signal_and_snr():
    f0 = ps.contour(np.arange(8000) / ps.SR, 150.0)
    a = ps.harmonic(f0, 10.0, np.random.default_rng(4))
    np.testing.assert_array_equal(a, ps.harmonic(f0, 10.0, np.random.default_rng(4)))
    clean = ps.harmonic(f0, 200.0, np.random.default_rng(4))
    noise = a - clean
    snr = 20 * np.log10(clean.std() / noise.std())
    assert abs(snr - 10.0) < 0.5


def test_gross_error_counts():
    t = np.linspace(0, 1, 101)
    f = np.full(101, 100.0)
    assert ps.gross_error(t, f, t, f) == (0.0, 1.0)
    octave = f.copy()
    octave[:25] *= 2
    gpe, rec = ps.gross_error(t, octave, t, f)
    assert gpe == pytest.approx(25 / 101) and rec == 1.0
    half_voiced = np.where(t < 0.5, 0.0, 115.0)  # 15 % off: not gross
    gpe, rec = ps.gross_error(t, half_voiced, t, f)
    assert gpe == 0.0 and rec == pytest.approx(np.mean(t >= 0.5))
    assert ps.gross_error(t, np.zeros(101), t, f) == (1.0, 0.0)


def test_bad_inputs():
    with pytest.raises(CuebenchError, match="f0"):
        ps.harmonic(np.array([100.0, -1.0]), 10.0, 0)
    with pytest.raises(CuebenchError, match="base"):
        ps.contour(np.linspace(0, 1, 10), 0.0)
    with pytest.raises(CuebenchError, match="no frame inside"):
        ps.gross_error([5.0], [100.0], [0.0, 1.0], [100.0, 100.0])
    with pytest.raises(CuebenchError, match="NaN"):
        ps.gross_error([0.5], [np.nan], [0.0, 1.0], [100.0, 100.0])
