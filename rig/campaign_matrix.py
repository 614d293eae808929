"""The robustness matrix (`rig robustness`) as a campaign: `[campaign.matrix]` in a spec.

Each case of the matrix (a criterion, an ordered pair of seeded frequencies that crosses one of its
switching points, an amplitude) is one task, for every combination of the spec's axes (any
configuration key: the plant spread of a matrix, or anything else). A task runs the case's two-step
session adaptive, its second step again from the state at the step at fixed min and max, and the
gain curves' values at its second frequency (`robustness.curve_gains`, `robustness.run_case`), so it
is a pure function of its configuration like any campaign task: cached, resumed, retried, run on
local processes or Dask.

    [campaign.matrix]
    seed = 2026                 # the frequencies: stratified log-uniform in [f_lo_hz, f_hi_hz]
    frequencies = 10
    amplitudes_mm = [1.0, 2.0, 5.0]
    criteria = ["safety", "comfort"]
    settle_s = 6.0
    measure_s = 2.0

The case's parameters travel in the task as `matrix.*` entries beside the axes; they are not
configuration keys.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

PREFIX = "matrix."
METRICS = ("right_fraction", "switches_after_settling", "median_error", "settle_s", "settle_periods",
           "gain_over_envelope", "passed")
F_MIN_HZ, F_MAX_HZ = 0.1, 50.0  # where the matrix's frequencies may be drawn: the identifiers' range and a margin
KEYS = {"seed", "frequencies", "amplitudes_mm", "criteria", "settle_s", "measure_s", "f_lo_hz", "f_hi_hz"}


@dataclass(frozen=True)
class MatrixSettings:
    seed: int = 0
    frequencies: int = 10
    amplitudes_m: tuple[float, ...] = (0.001, 0.002, 0.005)
    criteria: tuple[str, ...] = ("safety", "comfort")
    settle_s: float = 6.0
    measure_s: float = 2.0
    f_lo_hz: float = 0.5
    f_hi_hz: float = 20.0


def parse(table: dict, fail) -> MatrixSettings:
    """`fail(where, message)` raises the spec's error."""
    from viewer.gains import CRITERION_SIGNAL

    unknown = sorted(set(table) - KEYS)
    if unknown:
        fail(f"matrix.{unknown[0]}", f"unknown entry of [campaign.matrix]; expected some of {', '.join(sorted(KEYS))}")
    for name in ("amplitudes_mm", "criteria"):
        if name in table and (not isinstance(table[name], list) or not table[name]):
            fail(f"matrix.{name}", "a non-empty list")
    for name in ("seed", "frequencies"):
        if name in table and (not isinstance(table[name], int) or isinstance(table[name], bool)):
            fail(f"matrix.{name}", f"a whole number, got {table[name]!r}")
    try:
        m = MatrixSettings(int(table.get("seed", 0)), int(table.get("frequencies", 10)),
                           tuple(float(a) / 1000.0 for a in table.get("amplitudes_mm", [1.0, 2.0, 5.0])),
                           tuple(table.get("criteria", ["safety", "comfort"])), float(table.get("settle_s", 6.0)),
                           float(table.get("measure_s", 2.0)), float(table.get("f_lo_hz", 0.5)),
                           float(table.get("f_hi_hz", 20.0)))
    except (TypeError, ValueError) as exc:
        fail("matrix", f"a value of the wrong kind ({exc})")
    if m.frequencies < 2:
        fail("matrix.frequencies", f"at least 2, got {m.frequencies}")
    if not m.amplitudes_m or not all(math.isfinite(a) and a > 0 for a in m.amplitudes_m):
        fail("matrix.amplitudes_mm", "a non-empty list of positive amplitudes (mm)")
    if len(set(m.amplitudes_m)) != len(m.amplitudes_m) or len(set(m.criteria)) != len(m.criteria):
        fail("matrix.amplitudes_mm / criteria", "a value given twice (its tasks would be run twice)")
    for c in m.criteria:
        if c not in CRITERION_SIGNAL:
            fail("matrix.criteria", f"{c!r}: expected some of {', '.join(sorted(CRITERION_SIGNAL))}")
    if not F_MIN_HZ <= m.f_lo_hz < m.f_hi_hz <= F_MAX_HZ:
        fail("matrix.f_lo_hz / f_hi_hz", f"need {F_MIN_HZ:g} <= f_lo_hz < f_hi_hz <= {F_MAX_HZ:g} Hz, got "
                                         f"{m.f_lo_hz:g} and {m.f_hi_hz:g}")
    if not (math.isfinite(m.settle_s) and math.isfinite(m.measure_s) and m.settle_s > 0 and m.measure_s > 0):
        fail("matrix.settle_s / measure_s", f"finite and positive (s), got {m.settle_s} and {m.measure_s}")
    return m


def cases(m: MatrixSettings, config) -> list[tuple[tuple[str, object], ...]]:
    """The matrix's cases for one configuration, as task entries: every pair of the seeded
    frequencies that crosses a switching point of the criterion (the configuration's own points:
    computed, or given), at every amplitude."""
    from controller.switching import switching_points

    from . import robustness as rb
    from .strategies import linearised

    freqs = rb.draw_frequencies(m.frequencies, m.seed, m.f_lo_hz, m.f_hi_hz)
    out = []
    for criterion in m.criteria:
        sp = switching_points(config.controller, criterion, linearised(config.plant))
        points = sorted({f for _, pts, _ in sp.schedule for f in pts} | set(sp.points_hz))
        for f1, f2 in rb.crossing_pairs(freqs, points):
            for a in m.amplitudes_m:
                out.append(((PREFIX + "criterion", criterion), (PREFIX + "f1_hz", f1), (PREFIX + "f2_hz", f2),
                            (PREFIX + "amplitude_m", a)))
    return out


def is_case(overrides) -> bool:
    return any(k.startswith(PREFIX) for k, _ in overrides)


def run(config, overrides, identifier: str, m: MatrixSettings) -> dict[str, float]:
    """One case: adaptive, then its second step at fixed min and max; the matrix's figures of it."""
    from . import robustness as rb

    p = {k[len(PREFIX):]: v for k, v in overrides if k.startswith(PREFIX)}
    case = rb.Case(p["criterion"], p["f1_hz"], p["f2_hz"], p["amplitude_m"], rb.PlantVariant(), identifier)
    curves = rb.curve_gains(config, case.f2_hz, case.amplitude_m, m.settle_s, m.measure_s)
    r = rb.run_case(config, case, m.settle_s, m.measure_s, curves)
    return {"right_fraction": r.right_fraction, "switches_after_settling": float(r.switches),
            "median_error": r.median_error, "settle_s": r.settle_s, "settle_periods": r.settle_periods,
            "gain_over_envelope": r.gain_ratio, "passed": float(r.passed)}


def summary(rows: list[dict]) -> list[str]:
    """Per criterion: how many cases meet every target, and the worst cases."""
    from . import robustness as rb

    lines = ["## The matrix", "", f"Targets: right state >= {100 * rb.RIGHT_TARGET:g} % of the time, "
             f"<= {rb.SWITCH_TARGET} switch after settling, second-step gain <= {rb.GAIN_TARGET} x the envelope.", ""]
    done = [r for r in rows if not r["error"]]
    for criterion in sorted({r[PREFIX + "criterion"] for r in done}):
        mine = [r for r in done if r[PREFIX + "criterion"] == criterion]
        passed = sum(1 for r in mine if r["passed"] == 1.0)
        lines.append(f"- {criterion}: {passed} of {len(mine)} cases meet every target")
    lines += ["", "| criterion | identifier | step (Hz) | amplitude (mm) | right | switches | gain / envelope | "
              "configuration |", "|---|---|---|---:|---:|---:|---:|---|"]
    worst = sorted(done, key=lambda r: (r["passed"], r["right_fraction"], -r["gain_over_envelope"],
                                        -r["switches_after_settling"]))[:15]
    for r in worst:
        where = ", ".join(f"{k} = {v}" for k, v in r.items() if "." in k and not k.startswith(PREFIX)
                          and not k.endswith("_over_envelope")) or "-"
        right = r["right_fraction"]
        lines.append(f"| {r[PREFIX + 'criterion']} | {r['identifier']} | {r[PREFIX + 'f1_hz']:g} -> "
                     f"{r[PREFIX + 'f2_hz']:g} | {1000 * r[PREFIX + 'amplitude_m']:g} | {100 * right:.1f} % | "
                     f"{r['switches_after_settling']:.0f} | {r['gain_over_envelope']:.3f} | {where} |"
                     if math.isfinite(right) else
                     f"| {r[PREFIX + 'criterion']} | {r['identifier']} | - | - | - | - | - | {where} |")
    return lines + [""]
