"""The session file's datasets: names, units and descriptions (the contract of DESIGN.md)."""

from __future__ import annotations

from dataclasses import dataclass

import h5py
import numpy as np

FORMAT = "rig-session"
FORMAT_VERSION = 2  # 2: /estimates/points_amplitude_m


@dataclass(frozen=True)
class Column:
    name: str
    unit: str
    description: str
    dtype: object = np.float64


CRITERIA = ("none", "safety", "comfort", "travel")
MODES = ("min", "max", "passive", "fixed", "adaptive", "smooth", "skyhook", "groundhook", "safe")
LEVELS = ("debug", "info", "warning", "error", "fault")

CRITERION_DTYPE = h5py.enum_dtype({name: i for i, name in enumerate(CRITERIA)}, basetype="u1")
MODE_DTYPE = h5py.enum_dtype({name: i for i, name in enumerate(MODES)}, basetype="u1")

GROUPS: dict[str, tuple[Column, ...]] = {
    "signals": (
        Column("time", "s", "sample clock since session start"),
        Column("a_body", "m/s^2", "body (sprung mass) acceleration"),
        Column("a_wheel", "m/s^2", "wheel (unsprung mass) acceleration"),
        Column("defl_susp", "m", "suspension deflection z_m - z_M (compression positive)"),
        Column("defl_tyre", "m", "tyre deflection h - z_m (compression positive)"),
        Column("x_input", "m", "vibrator (kinematic input) displacement h"),
    ),
    "estimates": (
        Column("time", "s", "time of the estimate"),
        Column("frequency_hz", "Hz", "identified input frequency"),
        Column("amplitude", "m/s^2", "identified amplitude of the wheel acceleration"),
        Column("valid", "1", "estimate usable (amplitude above the gate, identifier locked)", np.bool_),
        Column("points_amplitude_m", "m", "input displacement amplitude the switching points in force were "
                                          "chosen for: the policy's last reading of it from the tyre force "
                                          "(beyond the calibrated amplitudes the nearest set's points apply; "
                                          "NaN before the first reading, and without an amplitude schedule)"),
    ),
    "control": (
        Column("time", "s", "time of the command"),
        Column("damping", "1", "damping command as sent: 0 = minimum .. 1 = maximum"),
        Column("criterion", "", "switching criterion in force", CRITERION_DTYPE),
        Column("mode", "", "damping strategy that produced the command", MODE_DTYPE),
    ),
    "timing": (
        Column("time", "s", "time of the real-time tick"),
        Column("latency_s", "s", "frame arrival to command sent"),
        Column("overrun", "1", "the tick missed its deadline", np.bool_),
    ),
}

TRUTH_INPUT = (
    Column("frequency_hz", "Hz", "input frequency as generated (the step's value for a stepped sine; "
                                 "NaN where the input has no single frequency)"),
    Column("amplitude_m", "m", "input amplitude as generated (set-point)"),
    Column("setpoint_m", "m", "vibrator set-point"),
)

# Plant states recorded under /truth by the simulated plant (mock and lockstep only).
TRUTH_STATES = (
    Column("z_body", "m", "body displacement from static position"),
    Column("v_body", "m/s", "body velocity"),
    Column("z_wheel", "m", "wheel displacement from static position"),
    Column("v_wheel", "m/s", "wheel velocity"),
    Column("v_input", "m/s", "vibrator velocity"),
    Column("damping_actual", "1", "damper valve position after its lag, 0 = min .. 1 = max"),
    Column("spring_force_n", "N", "spring and bump-stop force on the body (beyond the static preload)"),
    Column("damper_force_n", "N", "damper force on the body"),
    Column("friction_force_n", "N", "friction force on the body"),
    Column("tyre_force_n", "N", "total tyre contact force (zero when the tyre lifts off)"),
    Column("stuck", "1", "suspension held by static friction (1) or slipping (0)"),
)

# fixed-length strings: SWMR cannot append variable-length data (longer messages are cut)
EVENT_MESSAGE_BYTES = 240
EVENT_DTYPE = np.dtype([
    ("time", np.float64),
    ("level", "S8"),
    ("source", "S24"),
    ("message", f"S{EVENT_MESSAGE_BYTES}"),
])
