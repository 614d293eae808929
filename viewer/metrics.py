"""A session's figures of merit from its signals: ride comfort (ISO 2631-1 W_k), dynamic tyre load,
suspension travel, damper switches, loop timing.

Apart from the report (which draws with matplotlib) so that a campaign worker computing them per
task does not import a plotting library.
"""

from __future__ import annotations

import numpy as np

from .iso2631 import comfort_metrics


def session_metrics(sig: dict, truth: dict | None, control: dict | None, timing: dict | None, fs: float,
                    tyre_stiffness_n_m: float) -> dict[str, float]:
    m = {"duration_s": len(sig["time"]) / fs, "rms_a_body_m_s2": float(np.sqrt(np.mean(sig["a_body"] ** 2)))}
    m.update(comfort_metrics(sig["a_body"], fs))
    if truth is not None and "tyre_force_n" in truth and len(truth["tyre_force_n"]):
        m["rms_dynamic_tyre_load_n"] = float(np.std(truth["tyre_force_n"]))
    else:  # from the measured tyre deflection (dynamic load = k_m x tyre deflection)
        m["rms_dynamic_tyre_load_n"] = float(tyre_stiffness_n_m * np.std(sig["defl_tyre"]))
    m["rms_suspension_travel_m"] = float(np.sqrt(np.mean((sig["defl_susp"] - np.mean(sig["defl_susp"])) ** 2)))
    m["max_suspension_travel_m"] = float(np.max(np.abs(sig["defl_susp"])))
    if control is not None and len(control["damping"]):
        m["switches"] = int(np.count_nonzero(np.abs(np.diff(control["damping"])) > 0.5))
        m["mean_damping"] = float(np.mean(control["damping"]))
    if timing is not None and len(timing["overrun"]):
        m["overruns"] = int(np.count_nonzero(timing["overrun"]))
        lat = timing["latency_s"][np.isfinite(timing["latency_s"])]
        if lat.size:
            m["loop_latency_p99_s"] = float(np.percentile(lat, 99))  # frame read -> command sent, whole session
    return m
