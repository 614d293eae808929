"""`rig bench`: run every benchmark, print one table (each row beside its baseline), return JSON."""

from __future__ import annotations

import os
import platform
import time

import numpy as np
from rich.table import Table

from . import (
    batch_bench,
    campaign_bench,
    closed_loop_bench,
    daq_bench,
    estimators,
    identifiers,
    plant_lockstep,
    realtime_bench,
    recording_bench,
)

NO_PEER_REQUIREMENT = "none: a requirement of the issue, every case must pass"


def machine() -> dict:
    info = {"python": platform.python_version(), "machine": platform.machine(),
            "processor": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
            "system": f"{platform.system()} {platform.release()}"}
    try:
        cpuinfo = open("/proc/cpuinfo").read()
        info["cpu_model"] = next(line.split(":", 1)[1].strip() for line in cpuinfo.splitlines()
                                 if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    try:
        kb = int(next(line.split()[1] for line in open("/proc/meminfo") if line.startswith("MemTotal")))
        info["memory_gib"] = round(kb / 2**20, 1)
    except (OSError, StopIteration, ValueError):
        pass
    try:  # what the CPUs' frequency follows: "performance" holds it, "powersave"/"schedutil" move it
        info["cpu_governor"] = open("/sys/devices/system/cpu/cpu0/cpufreq/scaling_governor").read().strip()
    except OSError:
        info["cpu_governor"] = "not exposed (a VM without cpufreq)"
    from importlib.metadata import PackageNotFoundError, version

    packages = {}
    for name in ("numpy", "scipy", "numba", "numbalsoda", "h5py", "python-can", "rerun-sdk"):
        try:
            packages[name] = version(name)
        except PackageNotFoundError:
            pass
    info["packages"] = packages
    return info


def _plant_table(result: dict) -> Table:
    table = Table(title="plant alone in lockstep, fs = 1 kHz (errors: RMS vs reference / RMS of reference; "
                        "x real time: median \\[min, max] of the repetitions)")
    for col in ("implementation", "x real time", "runs", "err a_body", "err defl_susp", "err defl_tyre"):
        table.add_column(col, justify="right" if col != "implementation" else "left")
    for r in result["rows"]:
        e = r["error"]
        spread = (f" [{r['realtime_factor_min']:.0f}, {r['realtime_factor_max']:.0f}]"
                  if "realtime_factor_min" in r else "")
        table.add_row(r["name"], f"{r['realtime_factor']:.1f}{spread}", str(r.get("repeats", 1)),
                      f"{e['a_body']:.2e}", f"{e['defl_susp']:.2e}", f"{e['defl_tyre']:.2e}")
    return table


def _plant_verdict(plant: dict) -> str:
    default = next(r for r in plant["rows"] if r["kind"] == "kernel" and r["substeps"] == plant["default_substeps"])
    t = plant["targets"]
    if plant["peer"] is None:
        return (f"default kernel: {default['realtime_factor']:.0f} x real time; no compiled peer: "
                f"{plant['peer_missing']}, so the >= {t['speedup_vs_peer_min']:g} x target is not judged")
    met = (default["realtime_factor"] >= t["realtime_factor_min"]
           and plant["speedup_vs_peer"] >= t["speedup_vs_peer_min"] and plant["peer_equally_accurate"])
    return (f"default kernel ({plant['default_substeps']} substep): {default['realtime_factor']:.0f} x real time, "
            f"{plant['speedup_vs_peer']:.1f} x {plant['peer']} at equal accuracy (worst pair "
            f"{plant['speedup_vs_peer_min']:.1f} x)"
            f"{'' if plant['peer_equally_accurate'] else ' (the peer was never as accurate)'}"
            f", {plant['speedup_vs_baseline']:.0f} x {plant['baseline_compared']}; "
            f"{'meets' if met else 'MISSES'} the targets (>= {t['realtime_factor_min']:g} x real time, "
            f">= {t['speedup_vs_peer_min']:g} x the compiled peer)")


def run_all(config, quick: bool, console, seed: int = 0) -> dict:
    started = time.perf_counter()
    results = {"machine": machine(), "quick": quick, "seed": seed, "benchmarks": []}
    console.print("plant lockstep vs a compiled LSODA and solve_ivp ...")
    plant = plant_lockstep.run(config, quick=quick)
    results["benchmarks"].append(plant)
    console.print(_plant_table(plant))
    console.print(_plant_verdict(plant))
    console.print("identifiers ...")
    ident = identifiers.run(config, quick=quick)
    results["benchmarks"].append(ident)
    for table in _identifier_tables(ident):
        console.print(table)
    zc_loop = ident["closed_loop"]["loop, zero_crossing"]["realtime_factor"]
    console.print(f"closed loop with the zero-crossing identifier {zc_loop:.0f} x real time (target >= 1000)")
    console.print(f"estimators against the bound of their own span, and after steps (seed {seed}) ...")
    est = estimators.run(quick=quick, seed=seed)
    results["benchmarks"].append(est)
    console.print(_estimator_table(est))
    console.print("closed loop vs the same loop on the compiled peer, and around solve_ivp ...")
    peer_rtol = next((r["rtol"] for r in plant["rows"] if r["kind"] == "peer"), None)
    loop = closed_loop_bench.run(config, quick=quick, peer_rtol=peer_rtol)
    results["benchmarks"].append(loop)
    console.print("a 200-task campaign on one and on two local workers ...")
    camp = campaign_bench.run(quick=quick)
    results["benchmarks"].append(camp)
    console.print(f"campaign: two workers {camp['speedup_end_to_end']:.2f} x one end to end, "
                  f"{camp['speedup_task_phase']:.2f} x in the task phase")
    console.print("the batch kernel against the single-session path ...")
    bt = batch_bench.run(quick=quick, seed=seed)
    results["benchmarks"].append(bt)
    if "skipped" in bt:
        console.print(f"batch kernel: skipped ({bt['skipped']})")
    else:
        console.print("batch kernel: " + "; ".join(
            f"{s} {k['per_core_ratio']:.2f} x per core, {k['all_cores_ratio']:.2f} x on {bt['cores']} cores"
            + ("" if k["identical"] else " (signals differ!)") for s, k in bt["strategies"].items()))
    console.print("DAQ paths ...")
    daq = daq_bench.run(config, quick=quick)
    results["benchmarks"].append(daq)
    console.print(_daq_table(daq))
    console.print(_ring_table(daq["ring"]))
    console.print("the dashboard's recording of a long session ...")
    rec = recording_bench.run(quick=quick)
    results["benchmarks"].append(rec)
    console.print(_recording_table(rec))
    console.print("real-time session on mock hardware ...")
    rt = realtime_bench.run(config, quick=quick)
    results["benchmarks"].append(rt)
    console.print(_rt_table(rt))
    results["elapsed_s"] = time.perf_counter() - started
    results["summary"] = summary_rows(results)
    console.print(summary_table(results))
    return results


def _by_name(results: dict) -> dict:
    return {b["benchmark"]: b for b in results["benchmarks"]}


def summary_rows(results: dict) -> list[dict]:
    """Every benchmark as one row: ours, the baseline measured in the same run, the ratio (how many
    times better ours is), and the target."""
    b = _by_name(results)
    rows = []

    def row(benchmark, measure, ours, baseline_name, baseline, ratio, target, met, ratio_text=None):
        if ratio_text is None:
            ratio_text = "-" if ratio is None or ratio != ratio else f"{_num(ratio)} x better"
        rows.append({"benchmark": benchmark, "measure": measure, "ours": ours, "baseline_name": baseline_name,
                     "baseline": baseline, "ratio": ratio, "ratio_text": ratio_text, "target": target,
                     "met": None if met is None else bool(met)})

    p = b["plant_lockstep"]
    default = next(r for r in p["rows"] if r["kind"] == "kernel" and r["substeps"] == p["default_substeps"])
    if p["peer"] is not None:
        peer = next(r for r in p["rows"] if r["name"] == p["peer"])
        row("plant alone, lockstep", "x real time (median of the repetitions), at equal accuracy",
            default["realtime_factor"], peer["name"], peer["realtime_factor"], p["speedup_vs_peer"],
            ">= 2000 x real time, >= 10 x the compiled peer",
            default["realtime_factor"] >= 2000 and p["speedup_vs_peer"] >= 10 and p["peer_equally_accurate"])
    else:
        row("plant alone, lockstep", "x real time", default["realtime_factor"], p["peer_missing"], None, None,
            ">= 2000 x real time, >= 10 x the compiled peer", None)
    base = next(r for r in p["rows"] if r["name"] == p["baseline_compared"])
    row("plant alone, lockstep", "x real time vs an interpreted right-hand side", default["realtime_factor"],
        base["name"], base["realtime_factor"], p["speedup_vs_baseline"], "-", None)
    c = b["closed_loop"]
    cl_measure = f"x real time, the whole sweep (median of {c['ours']['repeats']} interleaved)"
    if c["peer"] is not None:
        agree = "same switch samples" if c["peer"]["same_switch_samples"] else "switches differ"
        row("closed loop, lockstep", f"{cl_measure}, vs the compiled peer ({agree})", c["ours"]["realtime_factor"],
            c["peer"]["name"], c["peer"]["realtime_factor"], c["speedup_vs_peer"], ">= 1000 x real time",
            c["ours"]["realtime_factor"] >= 1000)
    else:
        row("closed loop, lockstep", cl_measure, c["ours"]["realtime_factor"], c["peer_missing"], None, None,
            ">= 1000 x real time", c["ours"]["realtime_factor"] >= 1000)
    ps = c["per_sample"]
    row("closed loop, lockstep", "controller cost per sample (ns), each alone over the same session",
        ps["controller_ns_per_sample"], "the plant's (ns per sample)", ps["plant_ns_per_sample"], None,
        "<= 30 % of the plant's", ps["controller_over_plant"] <= c["targets"]["controller_over_plant_max"],
        ratio_text=f"{100 * ps['controller_over_plant']:.0f} % of the plant's")
    sim = c["rig_sim"]
    row("rig sim", f"x real time, a whole {sim['simulated_s']:g} s session with its gzip HDF5 file "
        f"(median of {sim['repeats']})", sim["realtime_factor"], "none: the figure the README quotes", None, None,
        "-", None)
    seg = c["ours_on_the_baseline_segment"]
    row("closed loop, lockstep", f"x real time, the first {seg['simulated_s']:g} s", seg["realtime_factor"],
        c["baseline"]["name"], c["baseline"]["realtime_factor"], c["speedup"], "-", None)
    cp = b.get("campaign")
    if cp is not None:
        one, two = (float(np.median(cp["end_to_end_s"][j])) for j in ("1", "2"))
        row(f"campaign, {cp['tasks']} tasks of {cp['session_s']:g} s", f"end to end, 2 local workers (s), median of "
            f"{cp['repetitions']} interleaved", two, "1 worker (s)", one, cp["speedup_end_to_end"],
            ">= 1.8 x one worker", cp["speedup_end_to_end"] >= cp["targets"]["speedup_min"],
            ratio_text=f"{cp['speedup_end_to_end']:.2f} x one worker")
        ph1, ph2 = (cp["task_phase_s"][j] for j in ("1", "2"))
        phase_text = (f"{cp['speedup_task_phase']:.2f} x one worker (runs {min(ph1):.2f}-{max(ph1):.2f} s and "
                      f"{min(ph2):.2f}-{max(ph2):.2f} s)")
        if cp["speedup_task_phase"] > 2.0:  # two workers on two cores cannot be more than twice one
            phase_text += f"; beyond the bound of 2: noise, the best runs' ratio is {min(ph1) / min(ph2):.2f}"
        row(f"campaign, {cp['tasks']} tasks of {cp['session_s']:g} s", "the task phase alone, workers started (s)",
            float(np.median(ph2)), "1 worker (s)", float(np.median(ph1)),
            cp["speedup_task_phase"], "-", None, ratio_text=phase_text)
        sh = cp.get("shipped")
        if sh:
            one, two = (float(np.median(sh["end_to_end_s"][j])) for j in ("1", "2"))
            row(f"campaign, {sh['spec']} ({sh['tasks']} tasks)", f"end to end, 2 local workers (s), median of "
                f"{sh['repetitions']} interleaved", two, "1 worker (s)", one, sh["speedup_end_to_end"], "-", None,
                ratio_text=f"{sh['speedup_end_to_end']:.2f} x one worker")
    bt = b.get("batch")
    if bt is not None and "skipped" not in bt:  # (a quick run skips it, and says so as it runs)
        for strategy, k in bt["strategies"].items():
            what = "with their controllers (adaptive)" if strategy == "adaptive" else "fixed minimum (the plant alone)"
            r1, rs = k["rates"]["batch, 1 thread"], k["rates"]["single"]
            same = "identical signals" if k["identical"] else "SIGNALS DIFFER: not comparable"
            row(f"batch kernel, {bt['sessions']} plants {what}, {bt['session_s']:g} s each",
                f"plant-samples per s per core, 1 thread, median of {bt['repetitions']} interleaved ({same})",
                r1["samples_per_s_per_core"], "the single-session path (robustness.simulate, one after the other)",
                rs["samples_per_s_per_core"], k["per_core_ratio"], ">= 3 x per core",
                k["identical"] and k["per_core_ratio"] >= bt["targets"]["per_core_ratio_min"],
                ratio_text=f"{k['per_core_ratio']:.2f} x per core: the same scalar work a sample, side by side")
            ra = k["rates"][f"batch, {bt['cores']} threads"]
            row(f"batch kernel, {bt['sessions']} plants {what}, {bt['session_s']:g} s each",
                f"plant-samples per s, {bt['cores']} threads", ra["samples_per_s"], "the single-session path, 1 core",
                rs["samples_per_s"], k["all_cores_ratio"], "-", None,
                ratio_text=f"{k['all_cores_ratio']:.2f} x on {bt['cores']} cores (the per-session Python is serial)")
    ident = b["identifiers"]
    est = b["estimators"]
    for r in est["rows"]:
        q = r["rmse_over_crlb_median"]
        note = " (below the bound: a bug in the comparison)" if r["any_below_the_bound"] else ""
        row(f"identifier {r['identifier']}", f"frequency RMSE / CRLB of its own span, 20 dB, median over "
            f"{len(r['accuracy'])} frequencies x {est['trials']} trials{note}", q, "Cramer-Rao bound", 1.0, 1.0 / q,
            "-", None, ratio_text=f"{q:.2f} x the bound")
    best = min(est["rows"], key=lambda r: r["rmse_over_crlb_median"])
    q = best["rmse_over_crlb_median"]
    row("identifiers, the best", f"frequency RMSE / CRLB of its own span ({best['identifier']})", q,
        "Cramer-Rao bound", 1.0, 1.0 / q, "<= 1.5 x the bound", q <= 1.5 and not best["any_below_the_bound"],
        ratio_text=f"{q:.2f} x the bound")
    for r in est["rows"]:
        # both grids judged: the fixed one the notes have reported since issue 11, and the drawn one
        grids = (r["steps_fixed_grid"], r["steps"])
        cases = sum(g["cases"] for g in grids)
        reacquired = sum(g["reacquired"] for g in grids)
        grid = (f"the fixed grid and {len(est['drawn_grid_hz'])} frequencies drawn with seed {est['seed']}, "
                f"x {est.get('noise_draws', 1)} noise draws")
        row(f"identifier {r['identifier']}", f"steps 0.5-20 Hz ({grid}), harmonics, 20 dB: re-acquired / {cases}",
            reacquired, NO_PEER_REQUIREMENT, None, None, "all", reacquired == cases)
        if all(g["has_target"] for g in grids):
            w = max((g["worst"] for g in grids), key=lambda c: c["settle_s"] / c["target_s"])
            within = sum(g["within_target"] for g in grids)
            row(f"identifier {r['identifier']}", f"settled within its target / {cases} (worst "
                f"{w['f0']:g} -> {w['f1']:g} Hz: {w['settle_s']:.2f} s, target {w['target_s']:.2f} s)",
                within, NO_PEER_REQUIREMENT, None, None, "all", within == cases)
        worst_median = max(g["median_error_max"] for g in grids)
        row(f"identifier {r['identifier']}", "median error after settling, worst step (%)",
            100 * worst_median, NO_PEER_REQUIREMENT, None, None, "<= 1 %", worst_median <= 0.01)
    worst = max(ident["rows"], key=lambda r: r["us_per_sample"])
    row("identifiers, cost", f"us per sample (worst: {worst['identifier']})", worst["us_per_sample"],
        "the 1 kHz sample period (us)", 1e6 / ident["sample_rate_hz"],
        (1e6 / ident["sample_rate_hz"]) / worst["us_per_sample"], "<= 2 us per sample", worst["us_per_sample"] <= 2.0)
    rt = b["realtime"]
    chosen = rt["variants"][rt["chosen"]]
    other = rt["variants"][rt["chosen"].replace(rt["pacing"], "timer" if rt["pacing"] == "frames" else "frames")]
    reps = f"median of {rt['repetitions']} interleaved"
    row("real-time loop", f"latency p99 at the devices, frame written -> command received (ms), {rt['chosen']}, {reps}",
        chosen["device_latency_p99_ms"], f"the other pacing ({'timer' if rt['pacing'] == 'frames' else 'frames'})",
        other["device_latency_p99_ms"], other["device_latency_p99_ms"] / chosen["device_latency_p99_ms"], "<= 1 ms",
        chosen["device_latency_p99_ms"] <= 1.0 and not chosen["faults"])
    row("real-time loop", "latency p99 in the loop, frame read -> command sent (ms)",
        1e3 * chosen["loop_latency_p99_s"], "none: the in-process part of the row above", None, None, "-", None)
    for name, v in rt["variants"].items():
        bare = v["bare_overrun_rate"]
        ratio = v["overrun_rate"] / bare if bare > 0 else float("inf")
        met = v["overrun_rate"] <= 1.5 * bare if bare > 0 else v["overrun_rate"] == 0
        row("real-time loop", f"overruns (% of scheduled ticks), {name}", 100 * v["overrun_rate"],
            "a bare loop beside it (same priority, same roles)", 100 * v["bare_overrun_rate"], None,
            "<= 1.5 x the bare loop", met, ratio_text=f"{ratio:.2f} x the bare loop")
    row("real-time loop", "tick CPU time p99, the whole tick (us)", 1e6 * chosen["tick_cpu_p99_s"],
        "none: a budget of the issue, not a peer", None, None, "<= 150 us", chosen["tick_cpu_p99_s"] <= 150e-6)
    row("real-time loop", "tick CPU time p99, woke -> commands sent (us)", 1e6 * chosen["tick_cpu_to_command_p99_s"],
        "none: the part of the row above before the commands", None, None, "-", None)
    row("viewer role", "CPU (% of a core)", 100 * chosen["viewer_cpu_share"], "none: a budget of the issue, not a peer",
        None, None, "<= 15 % of a core", chosen["viewer_cpu_share"] <= 0.15)
    d = b["daq"]
    lg = d["logger"]
    row("logger, 16 ch x 10 kHz SWMR", "CPU s per s of data", lg["whole_chunks"]["cpu_s_per_s_of_data"],
        "per-block appends", lg["per_block_appends"]["cpu_s_per_s_of_data"], lg["cpu_ratio"], "<= 5 % of a core",
        lg["whole_chunks"]["cpu_s_per_s_of_data"] <= 0.05)
    rg = d["ring"]
    best = rg["best_baseline"]
    # the honest number and why (the alternative to 5 x): a push after the producer's 1 ms
    # sleep runs on cold caches, the ring's compiled store and the pipe's write alike; what the ring
    # does that the others do not shows when the consumer stalls
    stall = rg["consumer_stall"]
    why = (f"{rg['push_p99_ratio']:.2f} x: after the producer's sleep a push runs on cold caches, "
           f"ring ({rg['paced']['ring']['push_p50_us']:.1f} us p50) and pipe "
           f"({rg['paced']['pipe']['push_p50_us']:.1f} us) alike (the harness alone: "
           f"{rg['floor']['push_p99_us']:.2f} us p99); consumer stalled {stall['stall_s']:g} s, push max: "
           + ", ".join(f"{k} {stall[k]['push_max_us']:.0f} us" for k in ("ring", "pipe", "queue", "shm+lock")))
    row("ring between processes", "push p99 (us) of a 1 kHz producer paced like the loop, median of runs",
        rg["paced"]["ring"]["push_p99_us"], best, rg["paced"][best]["push_p99_us"], rg["push_p99_ratio"],
        ">= 5 x the best baseline", rg["push_p99_ratio"] >= rg["targets"]["push_p99_ratio_min"], ratio_text=why)
    dec = d["decode"]
    row("frame decoding", "frames per s", dec["frames_per_s_large_reads"], "frame by frame",
        dec["frames_per_s_frame_by_frame"], dec["ratio"], ">= 20 kHz of frames", dec["frames_per_s_large_reads"] >= 2e4)
    r = b["recording"]
    ours, base = r["ours"], r["baseline"]
    minutes = f"{r['session_s'] / 60:g}-min session"
    compact = ours["ratio_optimized"] <= r["targets"]["ratio_to_bound_max"] and not ours["optimize_error"]
    row(f"dashboard .rrd, {minutes}", "chunks / the SDK's lower bound, at the end", ours["ratio_optimized"],
        "written batch by batch, not optimised", base["ratio_to_bound"],
        base["ratio_to_bound"] / ours["ratio_optimized"], "<= 4 x the bound", compact)
    row(f"dashboard .rrd, {minutes}", "rrd optimize at the end (s)", ours["optimize_s"],
        "optimising the batch-by-batch file", base["optimize_s"], base["optimize_s"] / ours["optimize_s"],
        "<= 5 s", ours["optimize_s"] <= r["targets"]["optimize_s_max"])
    row(f"dashboard .rrd, {minutes}", "viewer CPU writing it (s)", ours["writer_cpu_s"], "batch by batch",
        base["writer_cpu_s"], base["writer_cpu_s"] / ours["writer_cpu_s"], "-", None)
    return rows


def _recording_table(r: dict) -> Table:
    t = Table(title=f"dashboard recording of a {r['session_s']:g} s session (rerun rrd stats / optimize)")
    for c in ("file stream", "writer CPU (s)", "chunks", "x bound", "MiB", "optimize (s)", "chunks after",
              "x bound after", "MiB after"):
        t.add_column(c)
    for name, x in (("gathered (ours)", r["ours"]), ("batch by batch", r["baseline"])):
        t.add_row(name, f"{x['writer_cpu_s']:.1f}", f"{x['chunks']:,}", f"{x['ratio_to_bound']:.1f}", f"{x['mib']:.0f}",
                  f"{x['optimize_s']:.1f}", f"{x['chunks_optimized']:,}", f"{x['ratio_optimized']:.1f}",
                  f"{x['mib_optimized']:.0f}")
    return t


def _num(x) -> str:
    if x is None or (isinstance(x, float) and x != x):
        return "-"
    return f"{x:,.0f}" if abs(x) >= 100 else f"{x:.3g}"


def _baseline_text(r: dict) -> str:
    """The baseline's figure and name; a row without one says why (its name is the reason)."""
    if r["baseline"] is None:
        return r["baseline_name"] or "-"
    return f"{_num(r['baseline'])} ({r['baseline_name']})"


def _met(met) -> str:
    return "-" if met is None else ("yes" if met else "NO")


def summary_table(results: dict) -> Table:
    t = Table(title="rig bench: every benchmark beside its baseline, measured in the same run")
    for c in ("benchmark", "measure", "ours", "baseline", "ratio", "target", "met"):
        t.add_column(c, justify="right" if c in ("ours", "ratio") else "left")
    for r in results["summary"]:
        base = _baseline_text(r)
        t.add_row(r["benchmark"], r["measure"], _num(r["ours"]), base, r["ratio_text"], r["target"], _met(r["met"]))
    return t


def markdown(results: dict, command: str) -> str:
    """docs/benchmarks.md: the machine, the command, the one table."""
    m = results["machine"]
    lines = ["# Benchmarks", "",
             f"Generated by `{command}` ({'quick' if results['quick'] else 'full'} run, "
             f"{results['elapsed_s']:.0f} s); regenerate with the same command. Every row's baseline was measured "
             "in the same run on the same machine.", ""]
    for rerun in results.get("reruns", []):  # one benchmark measured again after a change, alone
        lines += [f"The `{rerun['benchmark']}` rows were measured again on {rerun['date']}, alone, after "
                  f"{rerun['why']} (`{rerun['command']}`); the other rows are the full run's.", ""]
    lines += ["## Machine", "",
             f"- CPU: {m.get('cpu_model', m['processor'])}, {m['cpus']} logical CPUs ({m['machine']})",
             f"- Memory: {m.get('memory_gib', '?')} GiB",
             f"- System: {m['system']}",
             f"- CPU governor: {m.get('cpu_governor', 'not recorded')}",
             f"- Python {m['python']}; " + ", ".join(f"{k} {v}" for k, v in m.get("packages", {}).items()), "",
             "## Results", "",
             "| benchmark | measure | ours | baseline (same run) | ratio | target | met |",
             "|---|---|---:|---|---:|---|---|"]
    for r in results["summary"]:
        base = _baseline_text(r)
        lines.append(f"| {r['benchmark']} | {r['measure']} | {_num(r['ours'])} | {base} | {r['ratio_text']} | "
                     f"{r['target']} | {_met(r['met']).replace('NO', '**no**')} |")
    lines += ["", "The detailed tables (every identifier at every noise level, settling, every kernel variant) "
              "are printed by the same command and kept in its JSON output.", ""]
    return "\n".join(lines)


def _rt_table(r: dict) -> Table:
    t = Table(title=f"real-time sessions, mock hardware, {r['sample_rate_hz']:g} Hz, {r['seconds']:g} s each, "
                    f"{r['repetitions']} interleaved repetitions (medians), a bare loop beside each")
    for c in ("pacing, viewer", "devices p50 / p99 (ms)", "loop p99 (ms)", "tick CPU p99 (us): whole / to command",
              "overruns", "bare loop overruns", "viewer CPU", "faults"):
        t.add_column(c, justify="left" if c == "pacing, viewer" else "right")
    for name, v in r["variants"].items():
        t.add_row(name, f"{v['device_latency_p50_ms']:.3f} / {v['device_latency_p99_ms']:.3f}",
                  f"{1e3 * v['loop_latency_p99_s']:.3f}",
                  f"{1e6 * v['tick_cpu_p99_s']:.0f} / {1e6 * v['tick_cpu_to_command_p99_s']:.0f}",
                  f"{100 * v['overrun_rate']:.2f} %", f"{100 * v['bare_overrun_rate']:.2f} %",
                  f"{100 * v['viewer_cpu_share']:.1f} %" if "none" not in name else "-", str(len(v["faults"])))
    return t


def _daq_table(r: dict) -> Table:
    t = Table(title="DAQ paths, each beside its baseline (same run)")
    for c in ("path", "ours", "baseline", "ratio"):
        t.add_column(c, justify="left" if c == "path" else "right")
    d = r["decode"]
    t.add_row("frame decoding, frames/s (large reads vs frame by frame)", f"{d['frames_per_s_large_reads']:,.0f}",
              f"{d['frames_per_s_frame_by_frame']:,.0f}", f"{d['ratio']:.1f} x")
    for rd in r["reader"]:
        t.add_row(f"serial driver on a pty at {rd['rate_hz']:g} Hz: CPU share, frames/s",
                  f"{100 * rd['cpu_share']:.1f} %, {rd['frames_per_s']:,.0f}", "", "")
    lg = r["logger"]
    ours, base = lg["whole_chunks"], lg["per_block_appends"]
    t.add_row("logger 16 ch x 10 kHz, SWMR: CPU s per s of data (whole chunks vs per-block appends)",
              f"{ours['cpu_s_per_s_of_data']:.3f} ({ours['rows_kept']}/{ours['rows_sent']} rows)",
              f"{base['cpu_s_per_s_of_data']:.3f} ({base['rows_kept']}/{base['rows_sent']} rows)",
              f"{lg['cpu_ratio']:.0f} x")
    rg = r["ring"]
    t.add_row(f"ring vs {rg['best_baseline']} (the best of queue, pipe, shm+lock), 16 floats at 1 kHz paced, "
              "logger-like consumer: push p50 / p99 (us)",
              f"{rg['paced']['ring']['push_p50_us']:.1f} / {rg['paced']['ring']['push_p99_us']:.1f}",
              f"{rg['paced'][rg['best_baseline']]['push_p50_us']:.1f} / "
              f"{rg['paced'][rg['best_baseline']]['push_p99_us']:.1f}", f"{rg['push_p99_ratio']:.1f} x (p99)")
    return t


def _ring_table(rg: dict) -> Table:
    stall_s = rg["consumer_stall"]["stall_s"]
    t = Table(title=f"ring between processes: a 1 kHz producer paced like the loop, a consumer polling every "
                    f"{1000 * rg['consumer_poll_s']:g} ms like the logger; median of {rg['repetitions']} "
                    f"interleaved runs of {rg['messages']} blocks; then the consumer stalls {stall_s:g} s")
    for c in ("transport", "push p50 / p99 / max (us)", "producer CPU per push (us)", "delivery p50 / p99 (ms)",
              "lost", "consumer stalls: push max (us), lost"):
        t.add_column(c, justify="left" if c == "transport" else "right")
    for kind, v in rg["paced"].items():
        st = rg["consumer_stall"][kind]
        t.add_row(kind, f"{v['push_p50_us']:.1f} / {v['push_p99_us']:.1f} / {v['push_max_us']:.0f}",
                  f"{v['producer_cpu_us_per_push']:.1f}", f"{v['delivery_p50_ms']:.1f} / {v['delivery_p99_ms']:.1f}",
                  f"{v['lost']:.0f}", f"{st['push_max_us']:.0f}, {st['lost']}")
    return t


def _estimator_table(result: dict) -> Table:
    t = Table(title=f"estimators: RMSE / CRLB of their own span ({result['snr_db']:g} dB, {result['trials']} trials "
                    "per frequency) and steps with harmonics")
    for c in ("estimator", "frequency (Hz)", "span (s)", "RMSE / CRLB", "re-acquired, fixed / drawn",
              "within target, fixed / drawn", "median error, worst"):
        t.add_column(c, justify="left" if c == "estimator" else "right")

    def within(st):
        return f"{st['within_target']} / {st['cases']}" if st["has_target"] else "no target"

    for r in result["rows"]:
        fixed, st = r["steps_fixed_grid"], r["steps"]
        for i, a in enumerate(r["accuracy"]):
            flag = " (!)" if a["below_the_bound"] else ""
            first = i == 0
            t.add_row(r["identifier"] if first else "", f"{a['frequency_hz']:g}", f"{a['span_s']:.3f}",
                      f"{a['rmse_over_crlb']:.2f}{flag}",
                      f"{fixed['reacquired']} / {fixed['cases']}, {st['reacquired']} / {st['cases']}" if first else "",
                      f"{within(fixed)}, {within(st)}" if first else "",
                      f"{100 * max(fixed['median_error_max'], st['median_error_max']):.2f} %" if first else "")
    t.caption = (f"fixed grid {', '.join(f'{f:g}' for f in result['fixed_grid_hz'])} Hz; drawn (seed {result['seed']}) "
                 f"{', '.join(f'{f:g}' for f in result['drawn_grid_hz'])} Hz")
    return t


def _identifier_tables(result: dict) -> list[Table]:
    t = Table(title="identifiers, fs = 1 kHz (RMSE / CRLB of a 0.5 s window; settling in periods, 2 % band)")
    cols = ["identifier", "0 dB", "10 dB", "20 dB", "30 dB", "bias 20 dB", "settle 2>4", "4>2", "10>13", "13>10",
            "lock loss", "harm. bias", "2-tone err", "chirp err", "false sw. hyst/none", "us/sample",
            "plant sweep err"]
    for c in cols:
        t.add_column(c, justify="left" if c == "identifier" else "right")
    sweep = result["plant_sweep_median_error"]
    for r in result["rows"]:
        q = r["rmse_over_crlb"]
        st = r["settle_periods"]
        fs = r["false_switches_20s"]
        t.add_row(r["identifier"], *(f"{q[k]:.2f}" for k in (0, 10, 20, 30)), f"{100 * r['bias_20db']:+.3f} %",
                  *(f"{v:.1f}" for v in st.values()), f"{100 * r['lock_loss_after_amplitude_step']:.1f} %",
                  f"{100 * r['harmonics_30pct_bias']:+.2f} %", f"{100 * r['two_tone_dominant_error']:+.2f} %",
                  f"{100 * r['chirp_median_error']:.2f} %",
                  f"{fs['with_hysteresis']} / {fs['without']}", f"{r['us_per_sample']:.2f}",
                  f"{100 * sweep[r['identifier']]:.1f} %")
    loop = Table(title="closed loop in lockstep: plant + identifier + policy, default sweep")
    for c in ("run", "simulated s", "wall s", "x real time"):
        loop.add_column(c, justify="left" if c == "run" else "right")
    for name, r in result["closed_loop"].items():
        loop.add_row(name, f"{r['simulated_s']:g}", f"{r['wall_s']:.3f}", f"{r['realtime_factor']:.0f}")
    return [t, loop]
