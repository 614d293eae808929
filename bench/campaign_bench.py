"""Benchmark: a 200-task campaign on one local worker against two (issue target: two >= 1.8 x one),
end to end as a user runs it (`rig campaign` in a fresh process: start, spec check, workers' start,
tasks, table, summary and plots), and the task phase alone (from the first task submitted to the
last result, the workers already started). Repetitions interleaved, each into an empty directory.
Beside it (full runs only), the shipped sensitivity campaign end to end on one and two workers.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

CONFIGS = Path(__file__).resolve().parent.parent / "configs"
REPEATS = 3
SHIPPED = "sensitivity"  # beside the synthetic campaign: a shipped one, as a user runs it
SHIPPED_REPEATS = 2


def _spec(directory: Path, tasks: int, duration_s: float) -> Path:
    path = directory / "scaling.toml"
    path.write_text(f'''[campaign]
name = "scaling"
base = "{CONFIGS / 'mock.toml'}"
profile = "road"
duration_s = {duration_s}
seed = 1
strategies = ["adaptive", "min"]
metrics = ["rms_dynamic_tyre_load_n", "weighted_rms_m_s2"]

[[campaign.axis]]
key = "plant.sprung_mass_kg"
random = {{low = 292.0, high = 438.0, n = {tasks // 2}}}
''')
    return path


_TASK_PHASE = """
import json, sys, time
from pathlib import Path
from rig.campaign import _groups, load_spec, make_executor, run_task, submit
spec = load_spec(sys.argv[1])
ex, close = make_executor("local", int(sys.argv[2]))
try:
    list(ex.map(run_task, [(spec, spec.tasks[0])] * int(sys.argv[2])))  # every worker started
    pending = dict(zip(spec.keys, spec.tasks))
    t0 = time.perf_counter()  # submitted as the campaign submits them (its axis combinations together)
    [f.result() for f in submit(ex, spec, pending, _groups(spec, pending))]
    print(json.dumps({"task_phase_s": time.perf_counter() - t0}))
finally:
    close()
"""


def _end_to_end(spec: Path, out: Path, jobs: int) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "rig", "campaign", str(spec), "--out", str(out), "--jobs", str(jobs)],
                   check=True, capture_output=True, timeout=1800)
    return time.perf_counter() - t0


def shipped(name: str = SHIPPED, repeats: int = SHIPPED_REPEATS) -> dict:
    """A shipped campaign end to end on one worker and on two, interleaved, each into an empty
    directory: the scaling a user sees on a campaign of the kind the project ships (its sessions
    are the whole default sweep, 41 s, four times the synthetic campaign's)."""
    spec = CONFIGS / "campaigns" / f"{name}.toml"
    walls: dict[int, list[float]] = {1: [], 2: []}
    with tempfile.TemporaryDirectory(prefix="rig-campaign-bench-") as tmp:
        for rep in range(repeats):
            for jobs in (1, 2):
                walls[jobs].append(_end_to_end(spec, Path(tmp) / f"{name}-{jobs}-{rep}", jobs))
    from rig.campaign import load_spec

    med = {j: float(np.median(v)) for j, v in walls.items()}
    return {"spec": f"configs/campaigns/{name}.toml", "tasks": len(load_spec(spec).tasks), "repetitions": repeats,
            "end_to_end_s": {str(j): v for j, v in walls.items()}, "speedup_end_to_end": med[1] / med[2]}


def run(quick: bool = False) -> dict:
    tasks = 40 if quick else 200
    duration_s = 5.0 if quick else 10.0
    repeats = 1 if quick else REPEATS
    walls: dict[int, list[float]] = {1: [], 2: []}
    phases: dict[int, list[float]] = {1: [], 2: []}
    with tempfile.TemporaryDirectory(prefix="rig-campaign-bench-") as tmp:
        spec = _spec(Path(tmp), tasks, duration_s)
        subprocess.run([sys.executable, "-m", "rig.cli", "compile"], check=True, capture_output=True, timeout=900)
        for rep in range(repeats):
            for jobs in (1, 2):
                walls[jobs].append(_end_to_end(spec, Path(tmp) / f"out-{jobs}-{rep}", jobs))
                done = subprocess.run([sys.executable, "-c", _TASK_PHASE, str(spec), str(jobs)], check=True,
                                      capture_output=True, text=True, timeout=900)
                phases[jobs].append(json.loads(done.stdout.strip().splitlines()[-1])["task_phase_s"])
    med = {j: float(np.median(v)) for j, v in walls.items()}
    med_phase = {j: float(np.median(v)) for j, v in phases.items()}
    return {
        "benchmark": "campaign",
        "tasks": tasks, "session_s": duration_s, "repetitions": repeats,
        "end_to_end_s": {str(j): v for j, v in walls.items()},
        "task_phase_s": {str(j): v for j, v in phases.items()},
        "speedup_end_to_end": med[1] / med[2],
        "speedup_task_phase": med_phase[1] / med_phase[2],
        "fixed_s_one_worker": med[1] - med_phase[1],  # what does not scale: start, spec, workers, writing
        "shipped": None if quick else shipped(),
        "targets": {"speedup_min": 1.8},
    }
