"""`rig bench`: run every benchmark, print one table (each row beside its baseline), return JSON."""

from __future__ import annotations

import os
import platform
import time

from rich.table import Table

from . import plant_lockstep


def machine() -> dict:
    return {"python": platform.python_version(), "machine": platform.machine(),
            "processor": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
            "system": f"{platform.system()} {platform.release()}"}


def _plant_table(result: dict) -> Table:
    table = Table(title="plant alone in lockstep, fs = 1 kHz (errors: RMS vs reference / RMS of reference)")
    for col in ("implementation", "x real time", "err a_body", "err defl_susp", "err defl_tyre"):
        table.add_column(col, justify="right" if col != "implementation" else "left")
    for r in result["rows"]:
        e = r["error"]
        table.add_row(r["name"], f"{r['realtime_factor']:.1f}", f"{e['a_body']:.2e}",
                      f"{e['defl_susp']:.2e}", f"{e['defl_tyre']:.2e}")
    return table


def run_all(config, quick: bool, console) -> dict:
    started = time.perf_counter()
    results = {"machine": machine(), "quick": quick, "benchmarks": []}
    console.print("plant lockstep vs solve_ivp ...")
    plant = plant_lockstep.run(config, quick=quick)
    results["benchmarks"].append(plant)
    console.print(_plant_table(plant))
    default = next(r for r in plant["rows"] if r["kind"] == "kernel" and r["substeps"] == plant["default_substeps"])
    verdict = "meets" if (default["realtime_factor"] >= plant["targets"]["realtime_factor_min"]
                          and plant["speedup_vs_baseline"] >= plant["targets"]["speedup_min"]) else "MISSES"
    console.print(f"default kernel ({plant['default_substeps']} substep): {default['realtime_factor']:.0f} x real "
                  f"time, {plant['speedup_vs_baseline']:.0f} x faster than {plant['baseline_compared']}"
                  f"{'' if plant['baseline_equally_accurate'] else ' (no baseline was as accurate)'}; "
                  f"{verdict} the targets (>= 2000 x real time, >= 50 x solve_ivp)")
    results["elapsed_s"] = time.perf_counter() - started
    return results
