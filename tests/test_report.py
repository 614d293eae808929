"""`rig report` and the ISO 2631-1 W_k weighting."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rig.cli import main
from viewer.iso2631 import comfort_metrics, weighted, wk_gain

# ISO 2631-1:1997, table 3: W_k (x 1000) at third-octave centre frequencies
PUBLISHED_WK = {0.5: 418, 1.0: 482, 2.0: 531, 4.0: 967, 5.0: 1039, 6.3: 1054, 8.0: 1036, 12.5: 902,
                20.0: 636, 31.5: 405}


def test_wk_matches_the_published_gains():
    f = np.array(list(PUBLISHED_WK))
    np.testing.assert_allclose(wk_gain(f) * 1000, list(PUBLISHED_WK.values()), rtol=0.01)


@pytest.mark.parametrize("freq", [1.0, 5.0, 16.0])
def test_the_digital_filter_applies_the_weighting(freq):
    t = np.arange(30000) / 1000.0
    y = weighted(np.sin(2 * np.pi * freq * t), 1000.0)
    assert np.sqrt(2 * np.mean(y[10000:] ** 2)) == pytest.approx(float(wk_gain(freq)[0]), rel=0.01)


@pytest.mark.parametrize("fs", [500.0, 1000.0, 2048.0])
def test_the_weighting_filters_as_scipy_would(fs):
    """Our section-by-section bilinear transform and compiled biquads against scipy.signal's design
    (tf2zpk, bilinear_zpk, zpk2sos) and sosfilt on the same noise."""
    from scipy import signal

    from viewer.iso2631 import wk_analog

    z, p, k = signal.tf2zpk(*wk_analog())
    reference = signal.zpk2sos(*signal.bilinear_zpk(z, p, k, fs))
    x = np.random.default_rng(7).normal(size=int(60 * fs))
    expected = signal.sosfilt(reference, x)
    assert np.max(np.abs(weighted(x, fs) - expected)) <= 1e-9 * np.sqrt(np.mean(expected**2))


def test_the_weighting_refuses_a_rate_too_low_for_it():
    with pytest.raises(ValueError, match="at least 250"):
        weighted(np.zeros(10), 200.0)


def test_vdv_and_mtvv_of_a_steady_sine():
    t = np.arange(60000) / 1000.0
    m = comfort_metrics(np.sin(2 * np.pi * 5.0 * t), 1000.0)
    w = float(wk_gain(5.0)[0])
    assert m["weighted_rms_m_s2"] == pytest.approx(w / np.sqrt(2), rel=0.01)
    assert m["mtvv_m_s2"] == pytest.approx(w / np.sqrt(2), rel=0.02)
    # VDV of a sine: (T * mean(a^4))^(1/4) with mean(sin^4) = 3/8
    assert m["vdv_m_s1_75"] == pytest.approx((60.0 * 3 / 8 * w**4) ** 0.25, rel=0.02)


def test_report_of_a_session(tmp_path, capsys):
    h5 = tmp_path / "s.h5"
    assert main(["sim", "--damping", "adaptive", "--duration", "15", "--out", str(h5)]) == 0
    assert main(["report", str(h5), "--out", str(tmp_path / "r")]) == 0
    capsys.readouterr()
    for name in ("time_histories.png", "estimates_and_damping.png"):
        assert (tmp_path / "r" / name).stat().st_size > 20_000
    metrics = json.loads((tmp_path / "r" / "metrics.json").read_text())
    assert metrics["weighted_rms_m_s2"] > 0 and metrics["vdv_m_s1_75"] > 0
    assert metrics["switches"] >= 1
    assert "weighted_rms_m_s2" in (tmp_path / "r" / "report.md").read_text()
    # a `rig run --out DIR` directory: its session.h5, the report in DIR/report
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    h5.rename(run_dir / "session.h5")
    assert main(["report", str(run_dir)]) == 0
    capsys.readouterr()
    again = json.loads((run_dir / "report" / "metrics.json").read_text())
    assert (again["weighted_rms_m_s2"], again["switches"]) == (metrics["weighted_rms_m_s2"], metrics["switches"])


@pytest.mark.timeout(420)
def test_report_of_a_study(short_study, capsys):
    study, _ = short_study
    assert main(["report", str(study)]) == 0
    capsys.readouterr()
    assert (study / "report" / "gain_curves.png").stat().st_size > 20_000
    text = (study / "report" / "report.md").read_text()
    assert "Worst gain ratio" in text and "adaptive" in text


def test_report_refuses_what_it_cannot_read(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert main(["report", str(tmp_path / "empty")]) == 2
    assert "not a study directory" in capsys.readouterr().err  # nor a run's
