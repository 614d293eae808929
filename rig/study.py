"""Stepped-sine studies: `rig calibrate` (measured crossovers) and `rig study` (the paper's figs 8 and 9).

Every run is a lockstep session written to disk (nothing measured is thrown away); gains come from
those files by lock-in, exactly as `rig gains` computes them.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import tomli_w

from controller.linear import CRITERION_OUTPUT, crossovers_hz
from controller.policy import MAX_SET_POINTS, without_narrow_bands
from controller.switching import SwitchingPoints, computed_points
from daq.session import open_session, read_group
from hil.profiles import (
    MultisineProfileConfig,
    RoadProfileConfig,
    SteppedSineProfileConfig,
    make_profile,
)
from viewer.gains import CRITERION_SIGNAL, GAIN_OUTPUTS, Step, StepGain, stepped_sine_gains

from .config import Config, plant_fingerprint
from .lockstep import SimSummary, run_lockstep
from .strategies import linearised, make_damping

# gain ratios within this of 1 mean "no preference" (friction can make min and max identical)
EQUAL_TOLERANCE = 0.01
REFINE_SPACING = 0.0075  # steps of calibrate's refinement around each crossover
Progress = Callable[[str], None]


def frequency_grid(points_hz: list[float], f_lo: float = 0.5, f_hi: float = 20.0, base_steps: int = 24,
                   near: tuple[float, ...] = (0.9, 0.96, 1.04, 1.1)) -> list[float]:
    """Log-spaced steps plus steps close around each point (to resolve where the curves cross)."""
    grid = set(np.round(np.geomspace(f_lo, f_hi, base_steps), 3))
    for p in points_hz:
        for k in near:
            if f_lo <= p * k <= f_hi:
                grid.add(round(p * k, 3))
    return sorted(float(f) for f in grid)


def stepped_config(config: Config, frequencies_hz: list[float], settle_s: float, measure_s: float) -> Config:
    base = config.profile if isinstance(config.profile, SteppedSineProfileConfig) else SteppedSineProfileConfig()
    profile = dataclasses.replace(base, frequencies_hz=list(frequencies_hz), settle_s=settle_s,
                                  measure_s=measure_s)
    session = dataclasses.replace(config.session, duration_s=0.0)
    return dataclasses.replace(config, profile=profile, session=session)


def session_gains(path: Path, config: Config) -> list[StepGain]:
    with open_session(path) as f:
        signals = read_group(f, "signals")
        fs = float(f.attrs["sample_rate_hz"])
    profile = make_profile(config.profile, fs, config.plant.vibrator)
    steps = [Step(s.frequency_hz, s.measure_start_s, s.end_s) for s in profile.steps()]
    return stepped_sine_gains(signals["time"], signals, steps, fs)


def crossovers_from_gains(freqs: list[float], g_min: list[float], g_max: list[float]) -> tuple[list[float], str]:
    """Where max and min damping trade places (log-log interpolation) and the setting below the first.
    Steps where the two are within EQUAL_TOLERANCE express no preference and are skipped."""
    return crossovers_from_ratios(freqs, log_ratios(g_min, g_max))


def log_ratios(g_min, g_max) -> np.ndarray:
    """log(g_max / g_min) per step: > 0 where minimum damping is better; NaN where both are zero
    (held by friction)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.log(np.asarray(g_max, dtype=float) / np.asarray(g_min, dtype=float))


def robust_log_ratios(ratios: list[np.ndarray]) -> np.ndarray:
    """One log ratio per step from several histories of it (the same step reached another way):
    the worst excess over the lower envelope of choosing maximum, less that of choosing minimum. Where
    friction makes two responses coexist, which one a step lands on depends on how it was reached
    (at 5 mm, minimum damping is better up to 1.171 Hz approached in 0.75 % steps, and 6.9 % worse
    at 1.172 Hz reached from 0.642 Hz); the sign then says which setting is nearer the envelope
    however the input got there. With one history it is that history's ratio."""
    r = np.vstack(ratios)
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN steps stay NaN
        return np.nanmax(np.maximum(r, 0.0), axis=0) - np.nanmax(np.maximum(-r, 0.0), axis=0)


def crossovers_from_ratios(freqs: list[float], r: np.ndarray) -> tuple[list[float], str]:
    """`crossovers_from_gains` on log ratios (`log_ratios`, `robust_log_ratios`)."""
    r = np.asarray(r, dtype=float)
    lf = np.log(np.asarray(freqs))
    decided = [i for i in range(len(r)) if np.isfinite(r[i]) and abs(r[i]) > EQUAL_TOLERANCE]
    points = []
    for a, b in zip(decided[:-1], decided[1:], strict=True):
        if r[a] * r[b] < 0:
            x = lf[a] + (lf[b] - lf[a]) * r[a] / (r[a] - r[b])
            points.append(float(math.exp(x)))
    first = "max" if decided and r[decided[0]] < 0 else "min"
    return points, first


def calibration_grid(config: Config, base_steps: int = 24) -> list[float]:
    """The frequency grid, denser around the linearised plant's crossovers of every criterion."""
    lp = linearised(config.plant)
    return frequency_grid(sorted({p for c in CRITERION_OUTPUT for p in crossovers_hz(lp, c)}), base_steps=base_steps)


@dataclass(frozen=True)
class Calibration:
    points: dict[str, SwitchingPoints]
    frequencies_hz: list[float]
    gains_min: list[StepGain]
    gains_max: list[StepGain]
    summaries: dict[str, SimSummary]
    amplitude_m: float  # the stepped sine's as configured (a step may be cut to what the vibrator can follow)
    refined_hz: list[float] = dataclasses.field(default_factory=list)  # the refinement's steps


def _fixed_gains(cfg: Config, sessions_dir: Path, name: str, progress: Progress | None,
                 summaries: dict[str, SimSummary] | None = None) -> dict[str, list[StepGain]]:
    """Stepped sines at min and max damping, each a session file, and their step gains."""
    gains = {}
    for setting in ("min", "max"):
        if progress:
            progress(f"stepped sine at {setting} damping ({len(cfg.profile.frequencies_hz)} steps{name})")
        path = sessions_dir / f"{setting}{name.replace(' ', '_').replace(',', '')}.h5"
        summary = run_lockstep(cfg, path, make_damping(cfg, setting))
        if summaries is not None:
            summaries[setting] = summary
        gains[setting] = session_gains(path, cfg)
    return gains


def refinement_steps(freqs: list[float], points_hz: list[float], spacing: float = REFINE_SPACING) -> list[float]:
    """Steps `spacing` apart strictly inside each grid interval that holds a point: where friction
    makes the crossing a jump (the suspension at min damping leaving its stuck branch), a log-log
    interpolation across a whole interval of the grid put it 0.9 % short at 2 mm."""
    out = set()
    for p in points_hz:
        i = int(np.searchsorted(freqs, p))
        if 0 < i < len(freqs):
            a, b = freqs[i - 1], freqs[i]
            n = int(math.ceil(math.log(b / a) / math.log1p(spacing)))
            out.update(round(float(f), 4) for f in np.geomspace(a, b, n + 1)[1:-1])
    return sorted(out)


def calibrate(config: Config, sessions_dir: Path, frequencies_hz: list[float] | None = None,
              settle_s: float = 8.0, measure_s: float = 2.0, progress: Progress | None = None,
              refine: bool = True) -> Calibration:
    """Stepped sines at minimum and maximum damping; the crossovers per criterion from their gains;
    with `refine`, a second pair of stepped sines inside every grid interval that holds one, and the
    crossovers again from both. Each refinement step is measured three ways: approached from the
    step before it (0.75 % below), and reached by a jump from the grid's lowest and from its highest
    frequency; its ratio is the three's robust one (`robust_log_ratios`)."""
    if frequencies_hz is None:
        frequencies_hz = calibration_grid(config)
    cfg = stepped_config(config, frequencies_hz, settle_s, measure_s)
    summaries = {}
    gains = _fixed_gains(cfg, sessions_dir, "", progress, summaries)

    def crossings(freqs, g_min, g_max):
        return {c: crossovers_from_gains(freqs, [abs(g.gains[CRITERION_SIGNAL[c]]) for g in g_min],
                                         [abs(g.gains[CRITERION_SIGNAL[c]]) for g in g_max])
                for c in CRITERION_OUTPUT}

    found = crossings(frequencies_hz, gains["min"], gains["max"])
    found_hz = sorted({p for pts, _ in found.values() for p in pts})
    fine = refinement_steps(list(frequencies_hz), found_hz) if refine else []
    if fine:
        fine_gains = _fixed_gains(stepped_config(config, fine, settle_s, measure_s), sessions_dir, ", refined",
                                  progress)
        histories = [fine_gains]
        for far in (frequencies_hz[0], frequencies_hz[-1]):
            jumps = [f for step in fine for f in (far, step)]
            g = _fixed_gains(stepped_config(config, jumps, settle_s, measure_s), sessions_dir,
                             f", refined, each from {far:g} Hz", progress)
            histories.append({setting: steps[1::2] for setting, steps in g.items()})
        found = {}
        for c in CRITERION_OUTPUT:
            def ratios(g_min, g_max, c=c):
                return log_ratios([abs(g.gains[CRITERION_SIGNAL[c]]) for g in g_min],
                                  [abs(g.gains[CRITERION_SIGNAL[c]]) for g in g_max])
            r_fine = robust_log_ratios([ratios(h["min"], h["max"]) for h in histories])
            merged = sorted(zip(list(frequencies_hz) + fine,
                                np.concatenate([ratios(gains["min"], gains["max"]), r_fine]), strict=True))
            found[c] = crossovers_from_ratios([m[0] for m in merged], np.array([m[1] for m in merged]))
    h = config.controller.hysteresis
    points = {c: SwitchingPoints(_kept_points(pts, c, h, cfg.profile.amplitude_m), first, "calibrated")
              for c, (pts, first) in found.items()}
    return Calibration(points, list(frequencies_hz), gains["min"], gains["max"], summaries, cfg.profile.amplitude_m,
                       fine)


def _kept_points(points: list[float], criterion: str, hysteresis: float, amplitude_m: float) -> list[float]:
    """The crossovers less the bands narrower than the hysteresis, which the policy drops anyway (the
    estimate's own ripple would cross them both ways): at 3.6 mm on a plant with 15 % more mass the
    travel gains crossed 10 times between 1.101 and 1.199 Hz, and a file of 10 points no command
    could load. More than a set holds even then is an error of the calibration, said here."""
    kept = without_narrow_bands(points, hysteresis)
    if len(kept) > MAX_SET_POINTS:
        raise ValueError(f"{criterion}: the min- and max-damping gains cross {len(kept)} times between "
                         f"{kept[0]:g} and {kept[-1]:g} Hz at {amplitude_m * 1000:g} mm, bands narrower than "
                         f"the {hysteresis:.0%} hysteresis left out; a set of switching points holds at most "
                         f"{MAX_SET_POINTS}")
    return kept


Schedule = dict[str, list[tuple[float, list[float], str]]]


def calibrate_schedule(config: Config, sessions_dir: Path, amplitudes_m: list[float],
                       frequencies_hz: list[float] | None = None, settle_s: float = 8.0, measure_s: float = 2.0,
                       progress: Progress | None = None) -> tuple[Schedule, list[Calibration]]:
    """`calibrate` at each input amplitude: per criterion, (amplitude, points, first setting)."""
    amplitudes_m = sorted(amplitudes_m)
    if not amplitudes_m or any(a <= 0 for a in amplitudes_m):
        raise ValueError(f"calibration amplitudes must be positive, got {amplitudes_m}")
    base = config.profile if isinstance(config.profile, SteppedSineProfileConfig) else SteppedSineProfileConfig()
    if frequencies_hz is None:
        # twice the study's density: at small amplitudes friction moves a crossover into a stretch
        # where the 24-step grid had 17 % between steps
        frequencies_hz = calibration_grid(config, base_steps=48)
    schedule: Schedule = {c: [] for c in CRITERION_OUTPUT}
    results = []
    for a in amplitudes_m:
        if progress:
            progress(f"amplitude {a * 1000:g} mm")
        cfg = dataclasses.replace(config, profile=dataclasses.replace(base, amplitude_m=a))
        cal = calibrate(cfg, sessions_dir / f"{a * 1000:g}mm", frequencies_hz, settle_s, measure_s, progress)
        results.append(cal)
        for c, pts in cal.points.items():
            schedule[c].append((a, list(pts.points_hz), pts.first))
    return schedule, results


def schedule_switching(schedule: Schedule) -> dict:
    """The [controller.switching] table of a schedule (each criterion's middle amplitude also as the
    plain lists, for tools that read those)."""
    sw: dict = {"source": "config", "amplitudes_m": [a for a, _, _ in next(iter(schedule.values()))]}
    for c, sets in schedule.items():
        mid = sets[len(sets) // 2]
        sw[f"{c}_hz"] = [round(p, 4) for p in mid[1]]
        sw[f"{c}_first"] = mid[2]
        sw[f"{c}_by_amplitude_hz"] = [[round(p, 4) for p in pts] for _, pts, _ in sets]
        sw[f"{c}_first_by_amplitude"] = [first for _, _, first in sets]
    return sw


def with_schedule(config: Config, schedule: Schedule) -> Config:
    from controller.config import SwitchingConfig

    sw = SwitchingConfig(**schedule_switching(schedule))
    return dataclasses.replace(config, controller=dataclasses.replace(config.controller, switching=sw))


def calibration_toml(config: Config, calibration: Calibration, schedule: Schedule | None = None) -> str:
    """The whole resolved configuration with the measured points in [controller.switching]: usable
    as it is with --config, or copy the table into another file."""
    data = config.to_dict()
    sw = {"source": "config"}
    for criterion, pts in calibration.points.items():
        sw[f"{criterion}_hz"] = [round(p, 4) for p in pts.points_hz]
        sw[f"{criterion}_first"] = pts.first
    if schedule:
        sw = schedule_switching(schedule)
    sw["calibrated_plant"] = plant_fingerprint(config.plant)
    data["controller"]["switching"] = sw
    header = (f"# rig calibrate, {dt.datetime.now(dt.UTC).isoformat(timespec='seconds')}: crossovers of the\n"
              f"# min- and max-damping first-harmonic gains, stepped sine of {calibration.amplitude_m * 1000:g} mm at "
              f"{len(calibration.frequencies_hz)} steps\n# from {calibration.frequencies_hz[0]:g} to "
              f"{calibration.frequencies_hz[-1]:g} Hz. Use: rig sim --config THIS_FILE --damping adaptive\n")
    return header + tomli_w.dumps(data)


# --- the study -----------------------------------------------------------------------------------

STRATEGY_FILES = ("min", "max", "adaptive", "adaptive-computed", "smooth", "skyhook")


@dataclass(frozen=True)
class StudyResult:
    frequencies_hz: list[float]
    gains: dict[str, list[StepGain]]
    points: dict[str, SwitchingPoints]  # "calibrated" and "computed" for the study's criterion
    worst_ratio: dict[str, dict[str, float]]  # strategy -> output -> max over steps of g / min(g_min, g_max)
    rms: dict[str, SimSummary]
    random_inputs: list[dict]


def envelope_ratios(gains: dict[str, list[StepGain]], strategy: str) -> dict[str, list[float]]:
    out = {}
    for name in GAIN_OUTPUTS:
        lower = [min(abs(a.gains[name]), abs(b.gains[name])) for a, b in zip(gains["min"], gains["max"], strict=True)]
        # a suspension held by friction has zero deflection gain whatever the damping: ratio 1
        out[name] = [abs(g.gains[name]) / lo if lo > 0 else (1.0 if g.gains[name] == 0 else math.inf)
                     for g, lo in zip(gains[strategy], lower, strict=True)]
    return out


def random_input_table(config: Config, criterion: str, points: SwitchingPoints, sessions_dir: Path,
                       duration_s: float, progress: Progress | None) -> list[dict]:
    """Beyond the paper: the same strategies on a polyharmonic input and ISO 8608 roads."""
    inputs = [("multisine 1.2 + 4 + 11 Hz", MultisineProfileConfig(duration_s=duration_s))]
    for road_class in ("B", "C"):
        for speed in (15.0, 30.0):
            inputs.append((f"ISO 8608 class {road_class}, {speed * 3.6:g} km/h",
                           RoadProfileConfig(road_class=road_class, speed_m_s=speed, duration_s=duration_s, seed=7)))
    strategies = [("min", "min", None), ("max", "max", None), ("passive", "passive", None),
                  ("adaptive (zero crossing)", "adaptive", "zero_crossing"), ("adaptive (fft)", "adaptive", "fft"),
                  ("skyhook", "skyhook", None), ("groundhook", "groundhook", None)]
    rows = []
    for i, (label, profile) in enumerate(inputs):
        cfg = dataclasses.replace(config, profile=profile, session=dataclasses.replace(config.session, duration_s=0.0))
        if progress:
            progress(f"random inputs: {label}")
        for name, spec, ident in strategies:
            damping = make_damping(cfg, spec, criterion, ident, points if spec == "adaptive" else None)
            summary = run_lockstep(cfg, sessions_dir / f"input{i}-{name.split()[0]}-{ident or spec}.h5", damping)
            rows.append({"input": label, "strategy": name, "rms_a_body": summary.rms["a_body"],
                         "rms_tyre_load_n": summary.dynamic_tyre_load_rms_n,
                         "rms_defl_susp_m": summary.rms["defl_susp"]})
    return rows


def run_study(config: Config, criterion: str, out_dir: Path, frequencies_hz: list[float] | None = None,
              settle_s: float = 8.0, measure_s: float = 2.0, random_duration_s: float = 60.0,
              progress: Progress | None = None) -> StudyResult:
    out_dir.mkdir(parents=True, exist_ok=True)
    lp = linearised(config.plant)
    computed = computed_points(lp, criterion)
    if frequencies_hz is None:
        frequencies_hz = frequency_grid(computed.points_hz)
    calibration = calibrate(config, out_dir, frequencies_hz, settle_s, measure_s, progress)
    calibrated = calibration.points[criterion]
    cfg = stepped_config(config, frequencies_hz, settle_s, measure_s)
    gains = {"min": calibration.gains_min, "max": calibration.gains_max}
    rms: dict[str, SimSummary] = dict(calibration.summaries)
    runs = [("adaptive", "adaptive", calibrated), ("adaptive-computed", "adaptive", computed),
            ("smooth", "smooth", calibrated), ("skyhook", "skyhook", None)]
    for name, spec, points in runs:
        if progress:
            progress(f"stepped sine, {name}")
        path = out_dir / f"{name}.h5"
        rms[name] = run_lockstep(cfg, path, make_damping(cfg, spec, criterion, None, points))
        gains[name] = session_gains(path, cfg)
    worst = {name: {out: max(r) for out, r in envelope_ratios(gains, name).items()} for name in gains}
    extras_dir = out_dir / "random-inputs"
    random_rows = random_input_table(config, criterion, calibrated, extras_dir, random_duration_s, progress)
    return StudyResult(list(frequencies_hz), gains, {"calibrated": calibrated, "computed": computed}, worst, rms,
                       random_rows)


def write_study(result: StudyResult, criterion: str, out_dir: Path) -> None:
    """gains.csv, gains.png (min, max, adaptive and the points) and summary.md."""
    from viewer.plots import plot_gain_curves

    names = list(result.gains)
    header = ["frequency_hz"] + [f"{n}_{out}" for n in names for out in GAIN_OUTPUTS]
    lines = [",".join(header)]
    for i, f in enumerate(result.frequencies_hz):
        cells = [f"{f:.4g}"] + [f"{abs(result.gains[n][i].gains[out]):.6e}" for n in names for out in GAIN_OUTPUTS]
        lines.append(",".join(cells))
    (out_dir / "gains.csv").write_text("\n".join(lines) + "\n")
    curves = {n: {out: [abs(g.gains[out]) for g in result.gains[n]] for out in GAIN_OUTPUTS}
              for n in ("min", "max", "adaptive")}
    calibrated = result.points["calibrated"]
    plot_gain_curves(out_dir / "gains.png", result.frequencies_hz, curves, calibrated.points_hz,
                     f"adaptive damping, {criterion} criterion, calibrated switching points "
                     + ", ".join(f"{p:.2f}" for p in calibrated.points_hz) + " Hz")
    target = CRITERION_SIGNAL[criterion]
    md = [f"# Adaptive damping study: {criterion} criterion", "",
          f"Stepped sine, {len(result.frequencies_hz)} steps {result.frequencies_hz[0]:g}-"
          f"{result.frequencies_hz[-1]:g} Hz, nonlinear plant. Switching points: calibrated "
          + ", ".join(f"{p:.3f}" for p in calibrated.points_hz) + f" Hz ({calibrated.first} below the first); "
          "computed from the linearised plant " + ", ".join(f"{p:.3f}" for p in result.points["computed"].points_hz)
          + " Hz.", "",
          "## Worst gain ratio to the lower envelope min(min, max) over all steps", "",
          "| strategy | " + " | ".join(GAIN_OUTPUTS) + " |", "|---|" + "---|" * len(GAIN_OUTPUTS)]
    for name, worst in result.worst_ratio.items():
        md.append(f"| {name} | " + " | ".join(
            (f"**{worst[o]:.3f}**" if o == target else f"{worst[o]:.3f}") for o in GAIN_OUTPUTS) + " |")
    md += ["", "The criterion's own output is in bold: the target is at most 1.03 at every step.", "",
           "## RMS over the whole stepped-sine run", "",
           "| strategy | body acceleration (m/s²) | dynamic tyre load (N) | suspension deflection (mm) |",
           "|---|---|---|---|"]
    for name, s in result.rms.items():
        md.append(f"| {name} | {s.rms['a_body']:.3f} | {s.dynamic_tyre_load_rms_n:.1f} | "
                  f"{1000 * s.rms['defl_susp']:.3f} |")
    md += ["", "## Beyond the paper: polyharmonic input and ISO 8608 roads", "",
           "| input | strategy | RMS body acceleration (m/s²) | RMS dynamic tyre load (N) "
           "| RMS suspension travel (mm) |",
           "|---|---|---|---|---|"]
    for row in result.random_inputs:
        md.append(f"| {row['input']} | {row['strategy']} | {row['rms_a_body']:.3f} | {row['rms_tyre_load_n']:.1f} | "
                  f"{1000 * row['rms_defl_susp_m']:.3f} |")
    md += ["", "Session files of every run are in this directory (random inputs under random-inputs/)."]
    (out_dir / "summary.md").write_text("\n".join(md) + "\n")
