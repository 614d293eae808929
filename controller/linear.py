"""The linearised quarter-car: transfer functions, gain curves, invariant points, switching table.

With s = j w and the input h, the plant's equations are linear in the damping c in both numerator
and denominator of every transfer function: H(c) = (A + c B) / (C + c D). Each gain is therefore
monotone in c at every frequency, so the lowest gain is reached at c_min or at c_max, and the
curves of all dampings meet where the gain does not depend on c (the invariant points).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

# Which output each switching criterion minimises.
CRITERION_OUTPUT = {"safety": "tyre_defl", "comfort": "body_acc", "travel": "susp_defl"}
OUTPUTS = ("body_acc", "susp_defl", "tyre_defl", "tyre_load")

# A local extremum of log(|H(c_max)| / |H(c_min)|) this close to 0 is a tangent invariant point.
TANGENCY_TOLERANCE = 1e-4


@dataclass(frozen=True)
class LinearPlant:
    """Small-signal parameters (SI): masses, stiffnesses, tyre damping, damper range."""

    M: float
    m: float
    k_M: float
    k_m: float
    c_m: float
    c_min: float
    c_max: float

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def _numerators_and_det(lp: LinearPlant, c: float, w: np.ndarray):
    """Cramer's rule on the 2x2 system of the body and wheel displacements per unit input."""
    s = 1j * w
    a11 = lp.M * s**2 + c * s + lp.k_M
    a12 = -(c * s + lp.k_M)
    a22 = lp.m * s**2 + (c + lp.c_m) * s + lp.k_M + lp.k_m
    b = lp.k_m + lp.c_m * s
    det = a11 * a22 - a12**2
    z_body = -a12 * b  # / det
    z_wheel = a11 * b  # / det
    numerators = {
        "body_acc": -(w**2) * z_body,           # (m/s^2) / m
        "susp_defl": z_wheel - z_body,          # m / m
        "tyre_defl": det - z_wheel,             # m / m
        "tyre_load": (lp.k_m + lp.c_m * s) * (det - z_wheel),  # N / m
        "wheel_disp": z_wheel,                  # m / m
    }
    return numerators, det


def response(lp: LinearPlant, c: float, frequency_hz) -> dict[str, np.ndarray]:
    """Complex frequency responses of every output to the input displacement, at damping c."""
    w = 2.0 * np.pi * np.asarray(frequency_hz, dtype=float)
    numerators, det = _numerators_and_det(lp, c, w)
    return {name: num / det for name, num in numerators.items()}


def gain(lp: LinearPlant, c: float, frequency_hz, output: str) -> np.ndarray:
    return np.abs(response(lp, c, frequency_hz)[output])


def natural_frequencies_hz(lp: LinearPlant) -> tuple[float, float]:
    """Undamped body and wheel modes of the two-mass system (tyre on a fixed ground)."""
    mass = np.diag([lp.M, lp.m])
    stiffness = np.array([[lp.k_M, -lp.k_M], [-lp.k_M, lp.k_M + lp.k_m]])
    w2 = np.sort(np.linalg.eigvals(np.linalg.solve(mass, stiffness)).real)
    return float(math.sqrt(w2[0]) / (2 * math.pi)), float(math.sqrt(w2[1]) / (2 * math.pi))


def _log_ratio(lp: LinearPlant, output: str, f):
    """log(|H(c_max)| / |H(c_min)|): negative where maximum damping gives the lower gain."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.log(gain(lp, lp.c_max, f, output)) - np.log(gain(lp, lp.c_min, f, output))


def _grid(f_lo: float, f_hi: float, n: int = 4000) -> np.ndarray:
    return np.geomspace(f_lo, f_hi, n)


def crossovers_hz(lp: LinearPlant, criterion: str, f_lo: float = 0.1, f_hi: float = 100.0) -> list[float]:
    """Frequencies where the min- and max-damping gain curves cross (the switching points)."""
    from scipy.optimize import brentq  # here: scipy.optimize is a third of every rig command's start

    output = CRITERION_OUTPUT[criterion]
    f = _grid(f_lo, f_hi)
    r = _log_ratio(lp, output, f)
    roots = []
    for i in np.nonzero(np.sign(r[:-1]) * np.sign(r[1:]) < 0)[0]:
        roots.append(brentq(lambda x: float(_log_ratio(lp, output, x)), f[i], f[i + 1], xtol=1e-12))
    return roots


def tangent_points_hz(lp: LinearPlant, criterion: str, f_lo: float = 0.1, f_hi: float = 100.0) -> list[float]:
    """Invariant points where the curves touch without crossing (the travel criterion's one)."""
    from scipy.optimize import minimize_scalar

    output = CRITERION_OUTPUT[criterion]
    f = _grid(f_lo, f_hi)
    r = _log_ratio(lp, output, f)
    points = []
    for i in range(1, len(f) - 1):
        if abs(r[i]) >= abs(r[i - 1]) or abs(r[i]) > abs(r[i + 1]):
            continue  # not a local minimum of |r|
        if r[i - 1] * r[i + 1] < 0:
            continue  # a crossing, found by crossovers_hz
        best = minimize_scalar(lambda x: abs(float(_log_ratio(lp, output, x))),
                               bounds=(f[i - 1], f[i + 1]), method="bounded",
                               options={"xatol": 1e-10})
        if best.fun < TANGENCY_TOLERANCE:
            points.append(float(best.x))
    return points


def invariant_points_hz(lp: LinearPlant, criterion: str) -> list[float]:
    """All invariant points of the criterion's output (crossings and tangencies), ascending."""
    return sorted(crossovers_hz(lp, criterion) + tangent_points_hz(lp, criterion))


def switching_table(lp: LinearPlant, criterion: str) -> list[dict]:
    """Bands between the crossovers, each with the setting ("min" or "max") of the lower gain."""
    output = CRITERION_OUTPUT[criterion]
    edges = [0.0] + crossovers_hz(lp, criterion) + [math.inf]
    bands = []
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        probe = math.sqrt(max(lo, 0.1) * min(hi, 100.0))  # inside the band, within the searched range
        setting = "max" if float(_log_ratio(lp, output, probe)) < 0 else "min"
        bands.append({"from_hz": lo, "to_hz": hi, "setting": setting})
    return bands


def analysis(lp: LinearPlant) -> dict:
    """What `rig invariants --json` prints: parameters, points per criterion and the table."""
    body, wheel = natural_frequencies_hz(lp)
    return {
        "parameters": lp.as_dict(),
        "natural_frequencies_hz": {"body": body, "wheel": wheel},
        "points_hz": {c: invariant_points_hz(lp, c) for c in CRITERION_OUTPUT},
        "crossovers_hz": {c: crossovers_hz(lp, c) for c in CRITERION_OUTPUT},
        "table": {c: switching_table(lp, c) for c in CRITERION_OUTPUT},
    }
