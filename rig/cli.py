"""The `rig` command: one entry point, one subcommand per job (DESIGN.md, "The command line")."""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import time
import tomllib
import warnings
from pathlib import Path

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table

from .config import CalibrationWarning, ConfigError, build_config, load_config

IDENTIFIER_NAMES = ("zero_crossing", "sogi_fll", "notch", "sine_fit", "fft")

# tables keep their columns when the output is a file or a pipe
console = Console(highlight=False, width=None if sys.stdout.isatty() else 180)
err_console = Console(stderr=True, highlight=False)


class UsageError(Exception):
    """A problem with what the user asked for: printed as one line, exit status 2."""


def _common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", default=None, metavar="FILE",
                        help="configuration file (default configs/mock.toml)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override a configuration key, e.g. --set plant.friction.coulomb_n=0 "
                             "(TOML values; repeatable)")


def _stepped_sine_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--frequencies", type=_frequency_list, metavar="F1,F2,...",
                        help="stepped-sine frequencies (default: a log grid, denser near the computed points)")
    parser.add_argument("--settle", type=float, default=8.0, metavar="S", help="settling time per step (s)")
    parser.add_argument("--measure", type=float, default=2.0, metavar="S", help="measuring time per step (s)")


def _add_session_commands(sub) -> None:
    """Sessions: real time and lockstep."""
    p = sub.add_parser("run", help="a real-time session (mock hardware by default)")
    _common(p)
    p.add_argument("--profile", help="profile name in configs/profiles/ or a .toml file")
    p.add_argument("--duration", type=float, help="session length in s (default: the profile's)")
    p.add_argument("--damping", help="strategy (default: the configuration's run.damping, adaptive)")
    p.add_argument("--out", default="session", metavar="DIR", help="session directory (default ./session)")
    p.add_argument("--viewer", choices=("none", "rrd", "serve", "connect"), default="rrd",
                   help="rrd: the live dashboard recorded to DIR/session.rrd (default); serve: also a web "
                        "viewer on 127.0.0.1 (its URL is printed); connect: also to the viewer at --viewer-url; none")
    p.add_argument("--viewer-url", metavar="URL", help="with --viewer connect: e.g. rerun+http://127.0.0.1:9876/proxy")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("sim", help="a lockstep session (plant and damping stepped together, no clock)")
    _common(p)
    p.add_argument("--profile", help="profile name in configs/profiles/ or a .toml file")
    p.add_argument("--duration", type=float, help="session length in s (default: the profile's)")
    p.add_argument("--damping", default="min",
                   help="min | max | passive | fixed:U | adaptive | smooth | skyhook | groundhook (default min)")
    p.add_argument("--criterion", choices=("safety", "comfort", "travel"),
                   help="switching criterion of adaptive / smooth (default: the configuration's)")
    p.add_argument("--identifier", choices=IDENTIFIER_NAMES,
                   help="frequency identifier (default: the configuration's)")
    p.add_argument("--out", required=True, metavar="FILE.h5", help="session file to write")
    p.set_defaults(func=cmd_sim)


def _add_analysis_commands(sub) -> None:
    """The linear analysis, gains, identification, calibration and studies."""
    p = sub.add_parser("invariants", help="invariant points and switching table of the linearised plant")
    _common(p)
    p.add_argument("--json", action="store_true", help="print JSON instead of tables")
    p.set_defaults(func=cmd_invariants)

    p = sub.add_parser("gains", help="first-harmonic gains per stepped-sine step (lock-in)")
    _common(p)
    p.add_argument("session", metavar="SESSION.h5")
    p.add_argument("--out", metavar="FILE.csv", help="write the gains as CSV")
    p.set_defaults(func=cmd_gains)

    p = sub.add_parser("score", help="was the damper right after each step of a stepped-sine session? "
                                     "(the robustness matrix's judgement; exit 1 if a step misses)")
    p.add_argument("session", metavar="SESSION.h5", help="a rig sim or rig run session of a stepped sine")
    p.add_argument("--criterion", choices=("safety", "comfort", "travel"),
                   help="default: the criterion the session's commands followed, else the configuration's")
    p.add_argument("--reference-min", metavar="MIN.h5",
                   help="the same profile recorded at fixed minimum damping (default: simulated on the "
                        "session's configured plant; give both references for a real rig)")
    p.add_argument("--reference-max", metavar="MAX.h5", help="the same at fixed maximum damping")
    p.add_argument("--out", metavar="FILE.csv", help="write the steps' scores as CSV")
    p.set_defaults(func=cmd_score)

    p = sub.add_parser("identify", help="run an identifier offline over a recorded a_wheel")
    _common(p)
    p.add_argument("session", metavar="SESSION.h5")
    p.add_argument("--identifier", choices=IDENTIFIER_NAMES, help="default: the configuration's")
    p.add_argument("--out", required=True, metavar="FILE.h5", help="session file with the /estimates")
    p.set_defaults(func=cmd_identify)

    p = sub.add_parser("calibrate", help="measure the min/max crossovers per criterion from stepped sines")
    _common(p)
    p.add_argument("--out", required=True, metavar="FILE.toml", help="configuration with the measured points")
    _stepped_sine_options(p)
    p.add_argument("--amplitudes", type=_amplitude_list, metavar="MM,...",
                   help="calibrate at each of these input amplitudes (mm): points scheduled by amplitude")
    p.set_defaults(func=cmd_calibrate)

    p = sub.add_parser("study", help="stepped-sine study of min, max, adaptive and more (the paper's figs 8, 9)")
    _common(p)
    p.add_argument("--criterion", choices=("safety", "comfort", "travel"), help="default: the configuration's")
    p.add_argument("--out", required=True, metavar="DIR")
    _stepped_sine_options(p)
    p.add_argument("--random-duration", type=float, default=60.0, metavar="S",
                   help="length of each polyharmonic and road run (s)")
    p.set_defaults(func=cmd_study)


def _add_robustness_command(sub) -> None:
    """The closed-loop matrix."""
    p = sub.add_parser("robustness", help="the closed-loop matrix: step pairs x amplitudes x plant spread")
    _common(p)
    p.add_argument("--criterion", action="append", choices=("safety", "comfort", "travel"),
                   help="repeatable (default: safety and comfort)")
    p.add_argument("--identifier", default=None, help="default: the configuration's")
    p.add_argument("--seed", type=int, default=0, help="draws the frequencies: each seed is a new grid")
    p.add_argument("--frequencies", type=int, default=10, metavar="N",
                   help="how many frequencies to draw over 0.5-20 Hz (stratified log-uniform)")
    p.add_argument("--amplitudes", type=_amplitude_list, default=[1.0, 2.0, 5.0], metavar="MM,...",
                   help="input amplitudes in mm (default 1,2,5)")
    p.add_argument("--spread", action="store_true",
                   help="also friction x0, x2 and both masses -15 %% / +15 %%")
    p.add_argument("--ideal-sensors", action="store_true", help="no sensor noise, offset or quantisation")
    p.add_argument("--calibrate", action="store_true",
                   help="first calibrate each plant at the matrix's amplitudes (rig calibrate --amplitudes) and "
                        "switch at the measured points, scheduled by amplitude")
    p.add_argument("--settle", type=float, default=6.0, metavar="S", help="settling time per step (s)")
    p.add_argument("--measure", type=float, default=2.0, metavar="S", help="measuring time per step (s)")
    p.add_argument("--jobs", type=int, default=0, metavar="J", help="processes (default: every CPU)")
    p.add_argument("--out", default="robustness", metavar="DIR", help="CSV and heat maps go here")
    p.set_defaults(func=cmd_robustness)


def _add_file_commands(sub) -> None:
    """What is done with session files afterwards."""
    p = sub.add_parser("replay", help="a session as a Rerun recording with the dashboard blueprint")
    _common(p)
    p.add_argument("session", metavar="SESSION.h5")
    p.add_argument("--rrd", required=True, metavar="FILE.rrd")
    p.set_defaults(func=cmd_replay)

    p = sub.add_parser("export", help="a session as MF4 (asammdf), Parquet or CSV, with units and descriptions")
    _common(p)
    p.add_argument("session", metavar="SESSION.h5")
    p.add_argument("--format", dest="fmt", required=True, choices=("mf4", "parquet", "csv"))
    p.add_argument("--out", metavar="FILE",
                   help="mf4: the file (default SESSION.mf4); parquet and csv: the prefix of one file per group "
                        "(default SESSION: SESSION.signals.csv, ...); an existing directory: into it")
    p.add_argument("--force", action="store_true", help="overwrite files that exist")
    p.set_defaults(func=cmd_export)

    p = sub.add_parser("report", help="figures and a summary of metrics for a session or a study directory")
    _common(p)
    p.add_argument("path", metavar="SESSION.h5|STUDY_DIR")
    p.add_argument("--out", metavar="DIR", help="default: a 'report' folder beside the input")
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("recover", help="a clean, normally openable copy of a session left by a crash")
    _common(p)
    p.add_argument("session", metavar="SESSION.h5")
    p.add_argument("--out", metavar="FILE.h5", help="default: SESSION.recovered.h5 beside it")
    p.set_defaults(func=cmd_recover)


def _add_tool_commands(sub) -> None:
    """Benchmarks, soak, fuzz and the kernels' compilation."""
    p = sub.add_parser("compile", help="compile and cache the numba kernels now (make setup runs it)")
    _common(p)
    p.set_defaults(func=cmd_compile)

    p = sub.add_parser("campaign", help="many lockstep sessions from a spec (axes x strategies), on local "
                                        "processes or Dask; resumes")
    p.add_argument("spec", metavar="SPEC.toml")
    p.add_argument("--out", required=True, metavar="DIR", help="results.parquet, summary.md, plots, tasks/ cache")
    p.add_argument("--executor", choices=("local", "dask"), default="local")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="worker processes (default: every CPU)")
    p.add_argument("--scheduler", metavar="tcp://HOST:8786", help="an existing Dask scheduler (with --executor dask)")
    p.set_defaults(func=cmd_campaign)

    p = sub.add_parser("devices", help="serial ports and CAN channels found; --probe: do the configured devices "
                                       "answer?")
    _common(p)
    p.add_argument("--probe", action="store_true",
                   help="open the configured port and bus and check the board and the ECUs (commands nothing "
                        "that moves); on mock hardware the emulator")
    p.set_defaults(func=cmd_devices)

    p = sub.add_parser("soak", help="a long mock session: memory, overruns, ring losses and file growth per interval")
    _common(p)
    p.add_argument("--minutes", type=float, default=10.0, help="session length (default 10)")
    p.add_argument("--interval-s", type=float, default=60.0, help="one row per this many seconds (default 60)")
    p.add_argument("--out", default="soak", help="the session directory (default ./soak)")
    p.add_argument("--viewer", choices=("rrd", "none"), default="rrd", help="with the viewer's .rrd sink (default)")
    p.add_argument("--profile", default=None,
                   help="the input (default: the ISO 8608 road, stretched to the soak's length)")
    p.add_argument("--json", dest="json_path", metavar="FILE", help="write the rows and trends as JSON")
    p.set_defaults(func=cmd_soak)

    p = sub.add_parser("fuzz", help="fuzz the frame decoder, the CAN path and the config loader; prints what it found")
    p.add_argument("--inputs", type=int, default=1_000_000, help="inputs in all, shared by the targets (default 10^6)")
    p.add_argument("--target", action="append", choices=("serial", "can", "config"),
                   help="a target to fuzz (repeatable; default all)")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="processes (default: one per CPU)")
    p.add_argument("--seed", type=int, default=0, help="the run's seed: a finding is reproducible by it")
    p.add_argument("--json", dest="json_path", metavar="FILE", help="write the counts and findings as JSON")
    p.set_defaults(func=cmd_fuzz)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="rig", description="Rig data acquisition and HIL service.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_session_commands(sub)
    _add_analysis_commands(sub)
    _add_robustness_command(sub)
    _add_file_commands(sub)
    _add_tool_commands(sub)
    _add_registered_commands(sub)
    return parser


def _add_registered_commands(sub) -> None:
    """Commands other packages register (entry-point group `rig.commands`: `register(subparsers)`),
    e.g. `rig bench` from the benchmarks. One that fails to load is named on stderr and left out:
    the rest of `rig` still works."""
    from importlib.metadata import entry_points

    for ep in entry_points(group="rig.commands"):
        try:
            ep.load()(sub)
        except Exception as exc:  # noqa: BLE001 - a broken add-on must not take `rig` down with it
            print(f"rig: warning: the command {ep.name!r} ({ep.value}) could not be loaded: {exc}", file=sys.stderr)


def _number_list(text: str, what: str, unit: str, high: float) -> list[float]:
    parts = text.split(",")
    try:
        if any(not p.strip() for p in parts):
            raise ValueError
        values = [float(v) for v in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated {what} in {unit}, got {text!r}") from None
    if any(not 0 < v <= high for v in values) or any(b <= a for a, b in zip(values, values[1:], strict=False)):
        raise argparse.ArgumentTypeError(f"expected increasing {what} in (0, {high:g}] {unit}, got {text!r}")
    return values


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"a seed is a whole number, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"a seed is not negative, got {value}")
    return value


def _frequency_list(text: str) -> list[float]:
    return _number_list(text, "frequencies", "Hz", 200.0)


def _amplitude_list(text: str) -> list[float]:
    """Input amplitudes in mm, within the reference vibrator's 50 mm stroke."""
    return _number_list(text, "amplitudes", "mm", 50.0)


def _positive(name: str, value: float) -> None:
    if not value > 0:
        raise UsageError(f"{name} must be > 0 s, got {value}")


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    previous = warnings.showwarning

    def plain_warning(message, category, filename, lineno, file=None, line=None):
        # the project's own warnings are for the user: one line, not a source location
        if issubclass(category, CalibrationWarning):
            print(f"rig {args.command}: warning: {message}", file=sys.stderr)
        else:
            previous(message, category, filename, lineno, file, line)

    warnings.showwarning = plain_warning
    try:
        return int(args.func(args) or 0)
    except (ConfigError, UsageError) as exc:
        _error(args.command, exc)
        return 2
    except (FileNotFoundError, FileExistsError, KeyError, ValueError, OSError) as exc:
        message = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        _error(args.command, message)
        return 1
    except KeyboardInterrupt:
        print(f"rig {args.command}: interrupted", file=sys.stderr)
        return 130
    finally:
        warnings.showwarning = previous


def _error(command: str, message) -> None:
    """One plain line on stderr (never wrapped), so scripts and people can read it."""
    print(f"rig {command}: error: {message}", file=sys.stderr)


# --- rig run -------------------------------------------------------------------------------------

def cmd_run(args) -> int:
    from .fork_server import FOR_SESSIONS, prestart

    prestart(FOR_SESSIONS)  # the roles' fork server imports them while this process imports the supervisor
    import numpy as np

    from .supervisor import run_session

    overrides = list(args.overrides)
    if args.damping:
        overrides.append(f'run.damping="{args.damping}"')
    config = load_config(args.config, overrides, profile=args.profile, duration_s=args.duration)
    if args.viewer == "connect" and not (args.viewer_url or "").startswith(("rerun+http://", "rerun+https://")):
        raise UsageError("--viewer connect needs --viewer-url rerun+http://HOST:PORT/proxy")
    if args.viewer_url and args.viewer != "connect":
        raise UsageError("--viewer-url goes with --viewer connect")
    result = run_session(config, Path(args.out), err_console, args.viewer, args.viewer_url)
    status = result.status
    table = Table(title=f"real-time session: {result.state}", show_header=False)
    c = status.get("counters", {})
    rows = [("session directory", str(result.out_dir)), ("session file", str(result.session_path)),
            *([("live dashboard", "\n".join(str(result.out_dir / r["file"]) + (f" ({r['description']})"
                                                                                  if r["description"] else "")
                                             for r in status.get("recordings", [])))]
              if args.viewer != "none" else []),
            ("samples", str(c.get("samples"))), ("overruns / skipped ticks", f"{c.get('overruns')} / "
                                                                            f"{c.get('skipped_ticks')}"),
            ("bad frames / frames missed", f"{c.get('bad_frames')} / {c.get('frames_missed')}"),
            ("lost ring blocks (logger)", str(c.get("lost_ring_blocks")))]
    loop_latency = np.asarray(result.report.get("latency_s", []))
    if loop_latency.size:
        rows.append(("latency p99 in the loop (frame read -> command sent)",
                     f"{1000 * np.percentile(loop_latency, 99):.3f} ms"))
    tick = status.get("tick", {})  # the supervisor's summary of the session's ticks (status.json's)
    if "tick_cpu_s" in tick and "tick_cpu_to_command_s" in tick:
        rows.append(("tick CPU time p99 (the whole tick / woke -> commands sent)",
                     f"{1e6 * tick['tick_cpu_s']['p99']:.0f} / {1e6 * tick['tick_cpu_to_command_s']['p99']:.0f} us"))
    device = status.get("mock_hardware", {}).get("device_latency")
    if device and device.get("commands"):
        rows.append(("latency p99 at the devices (frame written -> command received)",
                     f"{device['p99_ms']:.3f} ms ({device['over_two_periods']} frames waited over 2 periods)"))
    if result.fault:
        rows.append(("fault", result.fault))
    elif status.get("stopped_by"):
        rows.append(("ended", f"stopped early on request ({status['stopped_by']}): a tapered stop"))
    for k, v in rows:
        table.add_row(k, v)
    console.print(table)
    if result.fault:
        _error("run", f"session stopped on a fault: {result.fault}")
    return result.exit_code


# --- rig sim -------------------------------------------------------------------------------------

def _progress_bar() -> Progress:
    return Progress(TextColumn("[bold]{task.description}"), BarColumn(), TextColumn("{task.percentage:>5.1f} %"),
                    TimeElapsedColumn(), TimeRemainingColumn(), console=err_console, transient=True,
                    disable=not err_console.is_terminal)


def cmd_sim(args) -> int:
    from .lockstep import run_lockstep
    from .strategies import make_damping

    config = load_config(args.config, args.overrides, profile=args.profile, duration_s=args.duration)
    try:
        damping = make_damping(config, args.damping, args.criterion, args.identifier)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    with _progress_bar() as bar:
        task = bar.add_task("simulating", total=1)
        summary = run_lockstep(config, args.out, damping,
                               progress=lambda done, total: bar.update(task, completed=done, total=total))
    table = Table(title=f"lockstep session: {summary.path}", show_header=True)
    table.add_column("quantity")
    table.add_column("RMS", justify="right")
    table.add_column("peak", justify="right")
    table.add_column("unit")
    units = {"a_body": "m/s^2", "a_wheel": "m/s^2", "defl_susp": "mm", "defl_tyre": "mm", "x_input": "mm"}
    for name, unit in units.items():
        scale = 1000.0 if unit == "mm" else 1.0
        table.add_row(name, f"{summary.rms[name] * scale:.3f}", f"{summary.peak[name] * scale:.3f}", unit)
    table.add_row("dynamic tyre load", f"{summary.dynamic_tyre_load_rms_n:.1f}", "", "N")
    console.print(table)
    console.print(f"damping {damping.describe()}: mean u = {summary.mean_command:.3f}"
                  + (f", {summary.switches} switches" if summary.switches else ""))
    console.print(f"{summary.duration_s:g} s, {summary.samples} samples; tyre off the ground "
                  f"{100 * summary.lift_off_fraction:.2f} % "
                  f"of samples, on a bump stop {100 * summary.bump_stop_fraction:.2f} %, "
                  f"suspension stuck by friction {100 * summary.stuck_fraction:.1f} %")
    if summary.setpoint_beyond_vibrator:
        a, b = summary.beyond_from_to_s
        console.print(f"[yellow]warning:[/] {summary.setpoint_beyond_vibrator} samples of the profile asked more "
                      f"stroke or speed than the vibrator has (between {a:.3f} and {b:.3f} s); it followed within "
                      "its limits")
    console.print(f"wrote {summary.path}")
    return 0


# --- rig invariants ------------------------------------------------------------------------------

def cmd_invariants(args) -> int:
    from controller.linear import analysis

    from .strategies import linearised

    config = load_config(args.config, args.overrides)
    linear = linearised(config.plant)
    result = analysis(linear)
    if args.json:
        def finite(x):
            return None if isinstance(x, float) and math.isinf(x) else x
        for bands in result["table"].values():
            for band in bands:
                band["to_hz"] = finite(band["to_hz"])
        print(json.dumps(result, indent=2))
        return 0
    params = result["parameters"]
    console.print("linearised plant: " + ", ".join(f"{k} = {v:g}" for k, v in params.items()))
    nat = result["natural_frequencies_hz"]
    console.print(f"natural frequencies: body {nat['body']:.3f} Hz, wheel {nat['wheel']:.3f} Hz")
    points = Table(title="invariant points", show_header=True)
    points.add_column("criterion")
    points.add_column("output")
    points.add_column("points (Hz)")
    from controller.linear import CRITERION_OUTPUT
    for crit, pts in result["points_hz"].items():
        tangent = set(pts) - set(result["crossovers_hz"][crit])
        shown = ", ".join(f"{p:.3f}" + (" (tangent)" if p in tangent else "") for p in pts) or "none"
        points.add_row(crit, CRITERION_OUTPUT[crit], shown)
    console.print(points)
    table = Table(title="switching table: setting with the lower gain", show_header=True)
    table.add_column("criterion")
    table.add_column("band (Hz)")
    table.add_column("setting")
    for crit, bands in result["table"].items():
        for band in bands:
            hi = "inf" if math.isinf(band["to_hz"]) else f"{band['to_hz']:.3f}"
            table.add_row(crit, f"{band['from_hz']:.3f} - {hi}", band["setting"])
    console.print(table)
    if config.controller.switching.source == "config":
        # the loop switches at the configuration's own (measured) points, not at the linearised ones
        from controller.switching import switching_points

        points = {c: switching_points(config.controller, c, linear) for c in CRITERION_OUTPUT}
        by_amplitude = bool(config.controller.switching.amplitudes_m)
        rows = [(c, *row) for c, sp in points.items()
                for row in (sp.schedule if by_amplitude else [(None, sp.points_hz, sp.first)])]
        console.print(_switching_points_table("this configuration switches at its own points (controller."
                                              "switching.source = \"config\"), not at the ones above",
                                              rows, by_amplitude))
    return 0


def _switching_points_table(title: str, rows, by_amplitude: bool) -> Table:
    """rows: (criterion, input amplitude m or None, points Hz, setting below the first)."""
    table = Table(title=title)
    table.add_column("criterion")
    if by_amplitude:
        table.add_column("amplitude", justify="right")
    table.add_column("points (Hz)")
    table.add_column("below the first")
    for criterion, amplitude, pts, first in rows:
        shown = ", ".join(f"{p:.3f}" for p in pts) or "none"
        table.add_row(criterion, *([f"{amplitude * 1000:g} mm"] if by_amplitude else []), shown, first)
    return table


# --- rig gains -----------------------------------------------------------------------------------

def session_config(f, path):
    """The resolved configuration a session was recorded with, validated like a file."""
    text = f.attrs.get("config_toml")
    if not text:
        raise UsageError(f"{path}: the session carries no config_toml attribute")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise UsageError(f"{path}: config_toml is not valid TOML ({exc})") from None
    return build_config(data, {}, f"{path}:config_toml")


def cmd_gains(args) -> int:
    from daq.session import open_session, read_group
    from hil.profiles import SteppedSineProfileConfig, make_profile
    from viewer.gains import GAIN_OUTPUTS, Step, stepped_sine_gains, write_gains_csv

    with open_session(args.session) as f:
        config = session_config(f, args.session)
        if not isinstance(config.profile, SteppedSineProfileConfig):
            raise UsageError(f"{args.session}: gains need a stepped-sine session; this one's profile is "
                             f"{config.profile.kind!r}")
        fs = float(f.attrs["sample_rate_hz"])
        signals = read_group(f, "signals")
    profile = make_profile(config.profile, fs, config.plant.vibrator)
    t = signals["time"]
    steps = [Step(s.frequency_hz, s.measure_start_s, s.end_s) for s in profile.steps()
             if s.end_s <= t[-1] + 1.0 / fs + 1e-9]
    if not steps:
        raise UsageError(f"{args.session}: the session ends before the first step is measured")
    rows = stepped_sine_gains(t, signals, steps, fs)
    table = Table(title=f"first-harmonic gains: {args.session}", show_header=True)
    table.add_column("f (Hz)", justify="right")
    table.add_column("x (mm)", justify="right")
    for name in GAIN_OUTPUTS:
        table.add_column(f"{name} gain", justify="right")
        table.add_column("THD", justify="right")
    for r in rows:
        cells = [f"{r.frequency_hz:.3g}", f"{1000 * r.amplitude_m:.3f}"]
        for name in GAIN_OUTPUTS:
            cells += [f"{abs(r.gains[name]):.4g}", f"{100 * r.thd[name]:.1f} %"]
        table.add_row(*cells)
    console.print(table)
    if args.out:
        write_gains_csv(args.out, rows)
        console.print(f"wrote {args.out}")
    skipped = len(profile.steps()) - len(steps)
    if skipped:
        console.print(f"{skipped} step(s) not measured: the session ended before their window closed")
    return 0


def cmd_score(args) -> int:
    import csv

    from . import robustness as rb
    from .score import ScoreError, score_session

    if args.out and not Path(args.out).resolve().parent.is_dir():
        raise UsageError(f"--out {args.out}: no such directory {Path(args.out).resolve().parent}")
    try:
        with console.status("simulating the fixed-damping references" if args.reference_min is None
                            else "reading the references"):
            result = score_session(args.session, session_config, args.criterion, args.reference_min,
                                   args.reference_max)
    except ScoreError as exc:
        raise UsageError(str(exc)) from None
    table = Table(title=f"{result.criterion}: right damping state after each step: {args.session}")
    for col in ("step", "f (Hz)", "x (mm)", "gain min", "gain max", "right", "session / envelope",
                "right state", "switches", "targets"):
        table.add_column(col, justify="left" if col in ("right", "targets") else "right")
    for s in result.steps:
        table.add_row(str(s.index), f"{s.frequency_hz:.4g}", f"{1000 * s.amplitude_m:.3g}", f"{s.gain_min:.4g}",
                      f"{s.gain_max:.4g}", " and ".join(s.right_settings), f"{s.gain_ratio:.3f}",
                      f"{100 * s.right_fraction:.1f} %", str(s.switches), "met" if s.passed else "[red]missed[/]")
    console.print(table)
    console.print(f"reference: {result.reference}; judged from 1 s + 2 periods after each step to its end; "
                  f"targets: right >= {100 * rb.RIGHT_TARGET:g} %, <= {rb.SWITCH_TARGET} switch, gain <= "
                  f"{rb.GAIN_TARGET:g} x the envelope")
    if result.unmeasured:
        console.print(f"{result.unmeasured} step(s) not scored: the session ended before their window closed")
    console.print(f"{sum(s.passed for s in result.steps)} of {len(result.steps)} steps meet every target")
    if args.out:
        with open(args.out, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["step", "frequency_hz", "amplitude_m", "criterion", "gain_min", "gain_max", "gain_session",
                        "right_settings", "gain_ratio", "right_fraction", "switches", "passed"])
            for s in result.steps:
                w.writerow([s.index, s.frequency_hz, s.amplitude_m, result.criterion, f"{s.gain_min:.6g}",
                            f"{s.gain_max:.6g}", f"{s.gain_session:.6g}", "+".join(s.right_settings),
                            f"{s.gain_ratio:.4f}", f"{s.right_fraction:.4f}", s.switches, int(s.passed)])
        console.print(f"wrote {args.out}")
    return 0 if result.passed else 1


# --- rig identify, calibrate, study ------------------------------------------------------------

def cmd_identify(args) -> int:
    from .identify import identify

    config = load_config(args.config, args.overrides)
    name = args.identifier or config.controller.identifier
    with _progress_bar() as bar:
        task = bar.add_task(f"identify ({name})", total=1)
        summary = identify(args.session, args.out, name, config,
                           progress=lambda done, total: bar.update(task, completed=done, total=total))
    console.print(f"{name}: {summary.samples} samples, valid {100 * summary.valid_fraction:.1f} %, "
                  f"refused (not finite) {summary.refused_samples}")
    if not math.isnan(summary.median_error):
        console.print(f"against /truth: median |error| {100 * summary.median_error:.3f} %, within 2 %: "
                      f"{100 * summary.within_2_percent:.1f} % of valid samples")
        off = summary.longest_off
        console.print("longest stretch of valid estimates more than 2 % off: " + (
            "none" if off is None else f"{off.duration_s:.2f} s from {off.start_s:.2f} s "
                                       f"(read {off.estimate_hz:.3f} Hz, input {off.truth_hz:.3f} Hz)"))
    console.print(f"wrote {args.out}")
    return 0


def _step_progress(message: str) -> None:
    err_console.print(f"  {message} ...", markup=False, highlight=False)


def cmd_calibrate(args) -> int:
    from .study import calibrate, calibration_toml

    if args.settle < 0:
        raise UsageError(f"--settle must be >= 0 s, got {args.settle}")
    _positive("--measure", args.measure)
    if args.frequencies is not None and len(args.frequencies) < 2:
        raise UsageError("--frequencies: a crossover lies between two steps: give at least two")
    config = load_config(args.config, args.overrides, profile="stepped")
    out = Path(args.out)
    sessions = out.with_name(out.stem + "-sessions")
    if args.amplitudes:
        from .study import calibrate_schedule

        schedule, results = calibrate_schedule(config, sessions, [a / 1000.0 for a in args.amplitudes],
                                               args.frequencies, args.settle, args.measure, _step_progress)
        result = results[len(results) // 2]
    else:
        schedule = None
        result = calibrate(config, sessions, args.frequencies, args.settle, args.measure, _step_progress)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(calibration_toml(config, result, schedule))
    if schedule:
        rows = [(c, a, pts, first) for c, sets in schedule.items() for a, pts, first in sets]
    else:
        rows = [(c, None, pts.points_hz, pts.first) for c, pts in result.points.items()]
    console.print(_switching_points_table("measured switching points (crossovers of min and max damping)",
                                          rows, bool(schedule)))
    console.print(f"wrote {out} (sessions in {sessions})")
    return 0


def cmd_study(args) -> int:
    from .study import run_study, write_study

    _positive("--measure", args.measure)
    _positive("--random-duration", args.random_duration)
    config = load_config(args.config, args.overrides, profile="stepped")
    criterion = args.criterion or config.controller.criterion
    out = Path(args.out)
    result = run_study(config, criterion, out, args.frequencies, args.settle, args.measure, args.random_duration,
                       _step_progress)
    write_study(result, criterion, out)
    from viewer.gains import CRITERION_SIGNAL

    target = CRITERION_SIGNAL[criterion]
    table = Table(title=f"worst gain ratio to min(min, max) over {len(result.frequencies_hz)} steps")
    table.add_column("strategy")
    for name in ("defl_tyre", "a_body", "defl_susp"):
        table.add_column(name + (" *" if name == target else ""), justify="right")
    for name, worst in result.worst_ratio.items():
        table.add_row(name, *(f"{worst[o]:.3f}" for o in ("defl_tyre", "a_body", "defl_susp")))
    console.print(table)
    console.print(f"* the {criterion} criterion's output. Wrote {out}/gains.csv, gains.png, summary.md and the "
                  "session files")
    return 0


def _robustness_spec(args, config):
    """The matrix the options ask for, checked."""
    from controller.identifier import ESTIMATORS

    from . import robustness as rb

    _positive("--measure", args.measure)
    if args.settle < 1.0:
        raise UsageError(f"--settle must be >= 1 s (the right-state window starts 1 s after the step), "
                         f"got {args.settle}")
    if args.frequencies < 2:
        raise UsageError(f"--frequencies: a pair needs at least 2 frequencies, got {args.frequencies}")
    if args.jobs < 0:
        raise UsageError(f"--jobs must be >= 0 (0: every CPU), got {args.jobs}")
    if args.seed < 0:
        raise UsageError(f"--seed must be >= 0, got {args.seed}")
    beyond = None if args.calibrate else rb.beyond_calibration(config.controller.switching,
                                                                 [a / 1000.0 for a in args.amplitudes])
    if beyond:
        print(f"rig {args.command}: note: {beyond}", file=sys.stderr)
    variants = (rb.PlantVariant(),)
    if args.spread:
        variants += (rb.PlantVariant(friction=0.0), rb.PlantVariant(friction=2.0),
                     rb.PlantVariant(sprung_mass=0.85, unsprung_mass=0.85),
                     rb.PlantVariant(sprung_mass=1.15, unsprung_mass=1.15))
        if config.controller.switching.source == "config" and not args.calibrate:
            print(f"rig {args.command}: note: every plant of the spread switches at the configuration's points "
                  "(measured on the nominal plant, if calibrated): --calibrate measures each plant's own",
                  file=sys.stderr)
    identifier = args.identifier or config.controller.identifier
    if identifier not in ESTIMATORS:
        raise UsageError(f"--identifier must be one of {', '.join(sorted(ESTIMATORS))}, got {identifier!r}")
    return rb.MatrixSpec(criteria=tuple(args.criterion or ("safety", "comfort")),
                         amplitudes_m=tuple(a / 1000.0 for a in args.amplitudes), n_frequencies=args.frequencies,
                         seed=args.seed, identifier=identifier, variants=variants, settle_s=args.settle,
                         measure_s=args.measure, calibrate=args.calibrate)


def _robustness_table(args, config, spec, freqs, results) -> Table:
    """The worst 25 cases."""
    from . import robustness as rb

    table = Table(title=f"robustness, {spec.identifier}, {'calibrated' if args.calibrate else 'configured'} "
                        f"points, seed {args.seed}: frequencies "
                        + ", ".join(f"{f:g}" for f in freqs) + f" Hz; {rb.describe_sensors(config.sensors)}")
    # the settling column: when the estimate came within SETTLE_TOLERANCE of the input for good, after
    # the step; shown, not judged (a new user read 26 periods beside 100 % right as a miss)
    for col in ("criterion", "step", "mm", "plant", "right setting", "right", "switches", "median err",
                f"estimate within {100 * rb.SETTLE_TOLERANCE:g} % after (periods)", "gain ratio", "ok", "why"):
        table.add_column(col, justify="right" if col not in ("criterion", "plant", "step", "right setting", "why")
                         else "left")
    for r in results[:25]:
        c = r.case
        # where both are right (within the gain target of each other) the setting does not matter, and
        # only the switch count can miss
        right_setting = " and ".join(rb.right_settings(r.curve_min, r.curve_max, r.gain_floor))
        table.add_row(c.criterion, f"{c.f1_hz:g} -> {c.f2_hz:g} Hz", f"{c.amplitude_m * 1000:g}", c.variant.label,
                      right_setting, f"{100 * r.right_fraction:.1f} %", str(r.switches),
                      f"{100 * r.median_error:.2f} %", f"{r.settle_periods:.1f} ({r.settle_s:.2f} s)",
                      f"{r.gain_ratio:.3f}", "yes" if r.passed else "[red]no[/red]", rb.why(r))
    return table


def _robustness_summary(args, spec, results) -> None:
    from . import robustness as rb

    for criterion in spec.criteria:
        rs = [r for r in results if r.case.criterion == criterion]
        if not rs:
            console.print(f"{criterion}: no pair of the drawn frequencies crosses a switching point of this criterion "
                          f"({'as calibrated' if args.calibrate else 'computed: try --calibrate'}): no case")
        else:
            console.print(f"{criterion}: {sum(r.passed for r in rs)} of {len(rs)} cases meet every target "
                          f"(right >= {100 * rb.RIGHT_TARGET:g} %, <= {rb.SWITCH_TARGET} switch, gain <= "
                          f"{rb.GAIN_TARGET:g} x the envelope); worst right "
                          f"{100 * min(r.right_fraction for r in rs):.1f} %, "
                          f"most switches {max(r.switches for r in rs)}, worst gain ratio "
                          f"{max(r.gain_ratio for r in rs):.3f}")


def cmd_robustness(args) -> int:
    import dataclasses

    from hil.sensors import SensorConfig

    from . import robustness as rb

    config = load_config(args.config, args.overrides)
    if args.ideal_sensors:
        config = dataclasses.replace(config, sensors=SensorConfig())
    spec = _robustness_spec(args, config)
    with _progress_bar() as bar:
        task = bar.add_task("robustness matrix", total=1)
        freqs, results = rb.run_matrix(config, spec, args.jobs or None,
                                       lambda done, total: bar.update(task, completed=done, total=total))
    out = Path(args.out)
    rb.write_csv(out / "robustness.csv", results)
    drawn = [c for c in spec.criteria if any(r.case.criterion == c for r in results)]
    for criterion in drawn:
        rb.plot_heatmap(out / f"heatmap-{criterion}.png", results, criterion)
    console.print(_robustness_table(args, config, spec, freqs, results))
    _robustness_summary(args, spec, results)
    console.print(f"wrote {out}/robustness.csv" + "".join(f", heatmap-{c}.png" for c in drawn)
                  + (" (the 25 worst cases above)" if len(results) > 25 else ""))
    if not results:
        _error("robustness", "no case to run: no pair crosses a switching point")
        return 1
    return 1 if any(not r.passed for r in results) else 0


def cmd_compile(args) -> int:
    from .warm_up import compile_kernels

    config = load_config(args.config, args.overrides)
    with err_console.status("compiling") as status:
        seconds = compile_kernels(config, lambda what: status.update(f"compiling {what} (numba, once)"))
    console.print(f"kernels compiled and cached in {seconds:.0f} s")
    return 0


def cmd_replay(args) -> int:
    from viewer.replay import replay
    from viewer.rrd_file import optimize_rrd

    config = load_config(args.config, args.overrides)
    rows = replay(args.session, args.rrd, config.controller.amplitude_gate_m_s2)
    with err_console.status(f"optimising {args.rrd}"):
        optimized = optimize_rrd(args.rrd)
    console.print(f"recording {rows['recording_id']}: {rows['signals']} samples, {rows['estimates']} estimates, "
                  f"{rows['control']} commands, {rows['events']} events; wrote {args.rrd}")
    if optimized.error is not None:
        _error("replay", f"the recording is complete but was not optimised: {optimized.error}")
    else:
        console.print(optimized.describe())
    return 0


def cmd_export(args) -> int:
    from daq.export import export

    with _progress_bar() as bar:
        task = bar.add_task(f"exporting {args.fmt}", total=1)

        def progress(done, total):
            bar.update(task, completed=done, total=total)

        started = time.perf_counter()
        files = export(args.session, args.fmt, args.out, progress=progress, overwrite=args.force,
                       warn=lambda message: print(f"rig export: warning: {message}", file=sys.stderr))
    for path in files:
        console.print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB)")
    console.print(f"exported in {time.perf_counter() - started:.1f} s")
    return 0


def cmd_report(args) -> int:
    from controller.linear import CRITERION_OUTPUT, invariant_points_hz
    from daq.session import open_session
    from viewer.report import report_session, report_study

    from .strategies import linearised

    path = Path(args.path)
    out = Path(args.out) if args.out else (path / "report" if path.is_dir() else path.with_name(path.stem + "-report"))
    study = path.is_dir() and (path / "gains.csv").exists() and (path / "min.h5").exists()
    if path.is_dir() and not study:
        if not (path / "session.h5").exists():
            raise UsageError(f"{path}: not a study directory (needs gains.csv and min.h5 from rig study) nor a "
                             "run's (needs session.h5 from rig run)")
        path = path / "session.h5"  # a `rig run --out DIR`: its session, the report in DIR/report
    if study:
        with open_session(path / "min.h5") as f:
            config = session_config(f, path / "min.h5")
        lp = linearised(config.plant)
        result = report_study(path, out, {c: invariant_points_hz(lp, c) for c in CRITERION_OUTPUT})
    else:
        result = report_session(path, out)
        m = result["metrics"]
        console.print(f"RMS a_body {m['rms_a_body_m_s2']:.3f} m/s², W_k RMS {m['weighted_rms_m_s2']:.3f} m/s², "
                      f"VDV {m['vdv_m_s1_75']:.3f} m/s^1.75, dynamic tyre load {m['rms_dynamic_tyre_load_n']:.1f} N")
    console.print(f"wrote {out}/report.md and " + ", ".join(result["figures"]))
    return 0


def cmd_recover(args) -> int:
    from daq.session import recover

    src = Path(args.session)
    out = Path(args.out) if args.out else src.with_name(src.stem + ".recovered.h5")
    rows = recover(src, out)
    signals = rows.get("signals/time", 0)
    console.print(f"recovered {len(rows)} datasets, {signals} samples of /signals; wrote {out}")
    return 0


# --- rig campaign --------------------------------------------------------------------------------

def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt


def cmd_campaign(args) -> int:
    if args.jobs < 1:
        raise UsageError(f"--jobs must be at least 1, got {args.jobs}")
    if args.scheduler and args.executor != "dask":
        raise UsageError("--scheduler needs --executor dask")
    # a kill (SIGTERM) ends the campaign as Ctrl-C does, from its start (the spec's check of a large
    # campaign takes seconds): its executor closed, a Dask cluster's scratch space and the process
    # pool's files removed (killed outright they stayed in /tmp: see fork_server.scratch_dir)
    previous = signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        return _campaign(args)
    finally:
        signal.signal(signal.SIGTERM, previous)


def _campaign(args) -> int:
    if args.executor == "local":
        from .fork_server import FOR_CAMPAIGNS, prestart

        prestart(FOR_CAMPAIGNS)  # the workers' server loads the kernels while the spec is read
    from .campaign import SpecError, load_spec, run_campaign
    try:
        spec = load_spec(args.spec)
    except SpecError as exc:
        raise UsageError(str(exc)) from None
    except KeyboardInterrupt:
        console.print("interrupted while the spec was checked: no task ran")
        raise
    shape = " x ".join(str(len(a.values)) for a in spec.axes)
    if spec.matrix is not None:
        shape = (f"the matrix's cases (seed {spec.matrix.seed}, {spec.matrix.frequencies} frequencies, "
                 f"{len(spec.matrix.amplitudes_m)} amplitudes, {', '.join(spec.matrix.criteria)})"
                 + (f" on {shape} axis values" if shape else ""))
    else:
        shape = (f"{shape} axis values x " if shape else "") + f"{len(spec.strategies)} strategies"
    console.print(f"campaign {spec.name}: {len(spec.tasks)} tasks ({shape} x {len(spec.identifiers)} identifiers), "
                  f"{args.executor} executor, {args.jobs} workers")
    try:
        with _progress_bar() as bar:
            task = bar.add_task("campaign", total=len(spec.tasks))
            result = run_campaign(spec, Path(args.out), args.executor, args.jobs, args.scheduler,
                                  progress=lambda done, total: bar.update(task, completed=done, total=total))
    except KeyboardInterrupt:
        cache = Path(args.out) / "tasks"
        kept = sum(1 for key in spec.keys if (cache / f"{key}.json").exists())
        console.print(f"interrupted: {kept} of {len(spec.tasks)} tasks have their results in {cache}; the same "
                      "command again runs only the others")
        raise
    console.print(f"{result.ran} tasks ran, {result.cached} were done already, {result.failed} failed; "
                  f"wrote {Path(args.out) / 'results.parquet'} and summary.md")
    return 1 if result.failed else 0


# --- rig devices ---------------------------------------------------------------------------------

def cmd_devices(args) -> int:
    from rich.table import Table

    from .bring_up import PROBE_CHECKS, list_devices, probe

    found = list_devices()
    ports = Table(title="serial ports")
    for c in ("device", "description", "USB vid:pid", "serial number", "manufacturer"):
        ports.add_column(c)
    for p in found["serial"]:
        ports.add_row(p["device"], p["description"], p["usb"], p["serial_number"], p["manufacturer"])
    console.print(ports if found["serial"] else "no serial ports found")
    if found["can"]:
        buses = Table(title="CAN channels python-can detects")
        buses.add_column("interface")
        buses.add_column("channel")
        for c in found["can"]:
            buses.add_row(c["interface"], c["channel"])
        console.print(buses)
    else:
        console.print("no CAN adapter detected by python-can (socketcand servers are not detected: give host "
                      "and port in daq.can)")
    if not args.probe:
        return 0
    config = load_config(args.config, args.overrides)
    console.print(f"probing the {config.session.backend} devices of {args.config or 'configs/mock.toml'} ...")

    def show(check):
        mark = "[green]ok  [/green]" if check.ok else "[red]FAIL[/red]"
        console.print(f"{mark} {check.name}: {check.detail}")
        if not check.ok and check.fix:
            console.print(f"       fix: {check.fix}")

    checks = probe(config, progress=show)
    failed = [c for c in checks if not c.ok]
    ran = {c.name for c in checks}
    skipped = [name for name in PROBE_CHECKS if name not in ran and name != "mock hardware"]
    console.print(f"{len(checks) - len(failed)} of {len(checks)} checks passed"
                  + (f"; first failure: {failed[0].name}" if failed else "")
                  + (f"; not reached: {', '.join(skipped)}" if skipped else ""))
    return 1 if failed or skipped else 0


# --- rig soak ------------------------------------------------------------------------------------

def cmd_soak(args) -> int:
    import dataclasses
    import signal

    from .soak import soak

    if args.minutes <= 0 or args.interval_s <= 0:
        raise UsageError("--minutes and --interval-s must be positive")
    # a sweep ends after 40 s; the road profile is random input for as long as the soak lasts
    overrides = list(args.overrides) + ([] if args.profile else [f"profile.duration_s={60.0 * args.minutes + 1.0}"])
    config = load_config(args.config, overrides, profile=args.profile or "road")
    roles = ("supervisor", "emulator", "rt", "logger", "viewer")

    def show(row) -> None:
        rss = "  ".join(f"{r} {row.rss_mib.get(r, float('nan')):6.1f}" for r in roles)
        err_console.print(f"{row.elapsed_s / 60:5.1f} min  RSS MiB: {rss}  overruns {row.overruns}  "
                          f"lost blocks {row.lost_ring_blocks}  file {row.session_mib:7.1f} MiB", highlight=False)

    err_console.print(f"soak: {args.minutes:g} min mock session in {args.out}, a row every {args.interval_s:g} s "
                      "(Ctrl-C stops it early, tapered)")
    previous = signal.getsignal(signal.SIGINT)
    holder = {}
    signal.signal(signal.SIGINT, lambda *_: holder.get("stop", lambda: None)())
    try:
        result = soak(config, Path(args.out), args.minutes, args.interval_s, on_row=show, viewer=args.viewer,
                      on_start=lambda sup: holder.update(stop=sup.request_stop))
    finally:
        signal.signal(signal.SIGINT, previous)
    table = Table(title=f"rig soak: {args.minutes:g} min on mock hardware"
                        + (f" — FAULT: {result.fault}" if result.fault else ""))
    for col in ("min", *(f"RSS {r} (MiB)" for r in roles), "overruns", "lost ring blocks", "frames missed",
                "session.h5 (MiB)", ".rrd (MiB)"):
        table.add_column(col, justify="right")
    for r in result.rows:
        table.add_row(f"{r.elapsed_s / 60:.1f}", *(f"{r.rss_mib.get(x, float('nan')):.1f}" for x in roles),
                      str(r.overruns), str(r.lost_ring_blocks), str(r.frames_missed), f"{r.session_mib:.1f}",
                      f"{r.rrd_mib:.1f}")
    console.print(table)
    trends = result.trends()
    if trends:
        rss = ", ".join(f"{k} {v:+.2f}" for k, v in trends["rss_mib_per_min"].items())
        first, second = trends["overruns_per_min_first_half_vs_second"]
        console.print(f"trends per minute (after the first interval): RSS MiB {rss}; overruns "
                      f"{trends['overruns_per_min']:.1f} (per interval: first half {first:.1f}, second half "
                      f"{second:.1f}); session.h5 "
                      f"{trends['session_mib_per_min']:.2f} MiB, .rrd {trends['rrd_mib_per_min']:.2f} MiB; "
                      f"ring blocks lost in all: {trends['lost_ring_blocks']}", highlight=False)
    if args.json_path:
        Path(args.json_path).write_text(json.dumps({"minutes": args.minutes, "interval_s": args.interval_s,
                                                    "fault": result.fault, "trends": trends,
                                                    "rows": [dataclasses.asdict(r) for r in result.rows]}, indent=2))
        console.print(f"wrote {args.json_path}")
    return 1 if result.fault else 0


# --- rig fuzz ------------------------------------------------------------------------------------

FUZZ_CHUNK = 5000  # inputs per task: the progress bar's step and a finding's seed granularity


def cmd_fuzz(args) -> int:
    import multiprocessing as mp
    from collections import Counter

    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    from .fuzz import TARGETS

    if args.inputs < 1 or args.jobs < 1:
        raise UsageError("--inputs and --jobs must be at least 1")
    names = args.target or list(TARGETS)
    per_target = -(-args.inputs // len(names))
    tasks = []
    for t, name in enumerate(names):
        for k, start in enumerate(range(0, per_target, FUZZ_CHUNK)):
            tasks.append((name, min(FUZZ_CHUNK, per_target - start), args.seed * 1_000_000 + t * 10_000 + k))
    stats = {name: Counter() for name in names}
    findings: dict[str, dict[str, list]] = {name: {} for name in names}
    seconds = dict.fromkeys(names, 0.0)
    started = time.perf_counter()
    with Progress(TextColumn("fuzzing {task.description}"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("{task.fields[found]} findings"), TimeRemainingColumn(), console=err_console) as bar:
        total = per_target * len(names)
        task = bar.add_task(", ".join(names), total=total, found=0)
        with mp.get_context("spawn").Pool(args.jobs) as pool:
            for name, (s, f), took in pool.imap_unordered(_fuzz_task, tasks):
                stats[name].update(s)
                seconds[name] += took
                for key, (count, example) in f.items():
                    entry = findings[name].setdefault(key, [0, example])
                    entry[0] += count
                bar.update(task, advance=s["inputs"], found=sum(len(v) for v in findings.values()))
                done = sum(st["inputs"] for st in stats.values())
                if not err_console.is_terminal and done * 10 // total > (done - s["inputs"]) * 10 // total:
                    found = sum(len(v) for v in findings.values())  # a log's progress, every 10 %
                    err_console.print(f"fuzz: {done:,} / {total:,} inputs, {found} findings, "
                                      f"{time.perf_counter() - started:.0f} s")
    wall = time.perf_counter() - started
    table = Table(title=f"rig fuzz: {sum(s['inputs'] for s in stats.values()):,} inputs in {wall:.0f} s "
                        f"({args.jobs} processes, seed {args.seed})")
    for col in ("target", "what it tried", "inputs", "inputs/s", "what it counted", "findings"):
        table.add_column(col, justify="right" if col in ("inputs", "inputs/s", "findings") else "left")
    for name in names:
        s = stats[name]
        counted = ", ".join(f"{k} {v:,}" for k, v in sorted(s.items()) if k != "inputs")
        table.add_row(name, TARGETS[name].what, f"{s['inputs']:,}", f"{s['inputs'] / max(seconds[name], 1e-9):,.0f}",
                      counted, str(len(findings[name])))
    console.print(table)
    for name in names:
        for key, (count, example) in findings[name].items():
            console.print(f"[bold red]finding[/] in {name} ({count} inputs): {key}\n  first: {example}",
                          markup=True, highlight=False)
    if args.json_path:
        Path(args.json_path).write_text(json.dumps({
            "inputs": args.inputs, "seed": args.seed, "jobs": args.jobs, "wall_s": wall,
            "targets": {n: {"stats": dict(stats[n]), "cpu_s": seconds[n],
                            "findings": [{"error": k, "count": c, "example": e} for k, (c, e) in findings[n].items()]}
                        for n in names}}, indent=2))
        console.print(f"wrote {args.json_path}")
    return 1 if any(findings.values()) else 0


def _fuzz_task(task):
    from .fuzz import fuzz_chunk

    name, n, chunk_seed = task
    t0 = time.perf_counter()
    stats, found = fuzz_chunk(name, n, chunk_seed)
    return name, (stats, found), time.perf_counter() - t0


if __name__ == "__main__":
    sys.exit(main())
