"""What the roles of a real-time session share: ring layouts, the status array's slots, state codes,
and how status.json is written."""

from __future__ import annotations

import json
import os
from pathlib import Path

STATES = ("configured", "armed", "running", "stopping", "closed", "fault")
CONFIGURED, ARMED, RUNNING, STOPPING, CLOSED, FAULT = range(len(STATES))

# rings the real-time process produces (rows per block; unused rows carry time = NaN)
BLOCK_ROWS = 100
RING_BLOCKS = 256  # 25.6 s of history at 1 kHz: a slow disk loses its own frames, never the loop
SIGNAL_RING = ("time", "a_body", "a_wheel", "defl_susp", "defl_tyre", "x_input",
               "truth_frequency_hz", "truth_amplitude_m", "setpoint_m", "sequence")
ESTIMATE_RING = ("time", "frequency_hz", "amplitude", "valid", "points_amplitude_m")
CONTROL_RING = ("time", "damping", "criterion", "mode")
TIMING_RING = ("time", "latency_s", "overrun", "lateness_s", "read_s", "identify_s", "decide_s", "write_s")
# every CAN frame sent or received while running (direction 0 sent, 1 received), for the CAN log
CAN_RING = ("time", "direction", "arbitration_id", "dlc", "b0", "b1", "b2", "b3", "b4", "b5", "b6", "b7")
RINGS = {"signals": SIGNAL_RING, "estimates": ESTIMATE_RING, "control": CONTROL_RING, "timing": TIMING_RING,
         "can": CAN_RING}
VIEWER_RINGS = ("signals", "estimates", "control", "timing")  # what the live view draws (the CAN log is the logger's)

# slots of the shared status array (float64), written by the roles, read by the supervisor
(S_STATE, S_SAMPLES, S_OVERRUNS, S_BAD_FRAMES, S_FRAMES_MISSED, S_FREQUENCY, S_AMPLITUDE, S_DAMPING,
 S_LATENCY_P99, S_ELAPSED, S_DURATION, S_LATENESS_P99, S_TICKS, S_MAX_CONSECUTIVE, S_LOGGER_LOST,
 S_LOGGER_ROWS, S_VIEWER_BLOCKS, S_VALID, S_SKIPPED, S_TAPER, S_VIEWER_CPU, S_VIEWER_WALL,
 S_LOGGER_ERRNO, S_T_START, S_REPEATED) = range(25)  # S_T_START: time.monotonic() of the session's first tick
STATUS_SLOTS = 25

# exit codes of the real-time process
EXIT_OK, EXIT_FAULT, EXIT_ARMING_FAILED, EXIT_START_FAILED = 0, 3, 4, 5


def write_status_file(path: Path, data: dict) -> None:
    """status.json, atomically: a reader never sees half a file. Raises OSError (a full disk, say);
    the half-written temporary file is removed."""
    tmp = path.with_suffix(".json.tmp")
    try:
        tmp.write_text(json.dumps(data, indent=1))
        os.replace(tmp, path)
    except OSError:
        tmp.unlink(missing_ok=True)
        raise
