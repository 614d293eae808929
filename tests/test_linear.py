"""The linearised plant against the closed forms of theory.md."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.linear import (
    CRITERION_OUTPUT,
    LinearPlant,
    analysis,
    gain,
    invariant_points_hz,
    natural_frequencies_hz,
    response,
    switching_table,
)

M, m, K_M, K_T = 365.0, 41.0, 25_000.0, 290_000.0


def reference(k_M=K_M, c_m=0.0):
    return LinearPlant(M=M, m=m, k_M=k_M, k_m=K_T, c_m=c_m, c_min=500.0, c_max=3500.0)


def roots_hz(a, b, c):
    """Positive roots (in Hz) of a w^4 + b w^2 + c = 0."""
    disc = math.sqrt(b * b - 4 * a * c)
    return sorted(math.sqrt(w2) / (2 * math.pi) for w2 in ((-b - disc) / (2 * a), (-b + disc) / (2 * a)))


def closed_forms(k_M):
    comfort = sorted([math.sqrt(K_T / m) / (2 * math.pi)] + roots_hz(
        M * m, -(2 * k_M * (M + m) + M * K_T), 2 * k_M * K_T))
    safety = roots_hz(2 * M * m * (M + m), -(2 * k_M * (M + m) ** 2 + M * K_T * (M + 2 * m)),
                      2 * k_M * K_T * (M + m))
    travel = [math.sqrt(K_T / (M + m)) / (2 * math.pi)]
    return {"safety": safety, "comfort": comfort, "travel": travel}


@pytest.mark.parametrize("k_M", [20_000.0, 25_000.0, 30_000.0])
def test_invariant_points_match_closed_forms(k_M):
    lp = reference(k_M)
    expected = closed_forms(k_M)
    for criterion in CRITERION_OUTPUT:
        got = invariant_points_hz(lp, criterion)
        assert len(got) == len(expected[criterion]), criterion
        np.testing.assert_allclose(got, expected[criterion], rtol=1e-3)


def test_reference_numbers_of_theory():
    pts = analysis(reference())["points_hz"]
    np.testing.assert_allclose(pts["safety"], [1.658, 10.633], rtol=1e-3)
    np.testing.assert_allclose(pts["comfort"], [1.718, 13.385, 14.511], rtol=1e-3)
    np.testing.assert_allclose(pts["travel"], [4.254], rtol=1e-3)
    np.testing.assert_allclose(natural_frequencies_hz(reference()), [1.263, 13.955], rtol=1e-3)
    np.testing.assert_allclose(invariant_points_hz(reference(20_000.0), "safety"), [1.503, 10.494], rtol=1e-3)


def test_switching_table_of_theory():
    lp = reference()
    settings_of = {c: [b["setting"] for b in switching_table(lp, c)] for c in CRITERION_OUTPUT}
    assert settings_of["safety"] == ["max", "min", "max"]
    assert settings_of["comfort"] == ["max", "min", "max", "min"]
    assert settings_of["travel"] == ["max"]


def test_tyre_damping_narrows_the_comfort_band_until_it_vanishes():
    narrow = [b for b in switching_table(reference(c_m=50.0), "comfort") if b["setting"] == "max"]
    band_50 = narrow[1]["to_hz"] - narrow[1]["from_hz"]
    assert 0 < band_50 < 14.511 - 13.385
    assert [b["setting"] for b in switching_table(reference(c_m=100.0), "comfort")] == ["max", "min"]


def test_transfer_function_matches_theory_polynomial():
    lp = reference()
    f = np.array([0.5, 1.3, 4.0, 12.0, 20.0])
    s = 2j * np.pi * f
    c = 1200.0
    delta = M * m * s**4 + (M + m) * c * s**3 + (M * (K_M + K_T) + m * K_M) * s**2 + c * K_T * s + K_M * K_T
    r = response(lp, c, f)
    np.testing.assert_allclose(r["body_acc"], K_T * s**2 * (c * s + K_M) / delta, rtol=1e-9)
    np.testing.assert_allclose(r["susp_defl"], M * K_T * s**2 / delta, rtol=1e-9)
    np.testing.assert_allclose(r["tyre_defl"], s**2 * (M * m * s**2 + (M + m) * (c * s + K_M)) / delta, rtol=1e-9)


@settings(max_examples=200, deadline=None)
@given(f=st.floats(0.2, 50.0), c=st.floats(500.0, 3500.0), output=st.sampled_from(sorted(CRITERION_OUTPUT.values())))
def test_gain_lies_between_min_and_max_damping(f, c, output):
    # theory.md: with c_m = 0 every gain is monotone in c (with c_m > 0 not exactly: near the wheel
    # mode a body-acceleration gain between the extremes can poke out by a fraction of a percent)
    lp = reference(c_m=0.0)
    g = float(gain(lp, c, f, output))
    lo, hi = sorted([float(gain(lp, 500.0, f, output)), float(gain(lp, 3500.0, f, output))])
    assert lo * (1 - 1e-9) <= g <= hi * (1 + 1e-9)
