"""The command line as a user meets it: a real process, exit codes, JSON output, the benchmark."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from bench import plant_lsoda
from rig.cli import main
from rig.config import load_config

from .conftest import REPO


def run_rig(*args):
    return subprocess.run([sys.executable, "-m", "rig.cli", *args], capture_output=True, text=True, cwd=REPO,
                          timeout=120)


def test_invariants_json_in_a_real_process():
    proc = run_rig("invariants", "--json", "--set", "plant.tyre.damping_ns_m=0")
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    assert set(result["parameters"]) == {"M", "m", "k_M", "k_m", "c_m", "c_min", "c_max"}
    assert result["parameters"]["c_m"] == 0.0
    assert result["parameters"]["c_min"] == pytest.approx(500.0)
    assert result["parameters"]["c_max"] == pytest.approx(3500.0)
    assert result["points_hz"]["safety"] == pytest.approx([1.658, 10.633], rel=1e-3)
    assert result["points_hz"]["comfort"] == pytest.approx([1.718, 13.385, 14.511], rel=1e-3)
    assert result["points_hz"]["travel"] == pytest.approx([4.254], rel=1e-3)
    safety = result["table"]["safety"]
    assert [b["setting"] for b in safety] == ["max", "min", "max"]
    assert safety[-1]["to_hz"] is None  # open-ended band


def test_invariants_table(capsys):
    assert main(["invariants"]) == 0
    out = capsys.readouterr().out
    assert "switching table" in out and "safety" in out and "1.658" in out


def test_invariants_names_the_measured_points_a_calibrated_configuration_switches_at(capsys):
    # the linearised points are not the ones such a configuration uses: a new user read them as if.
    # The default configuration switches at its plant's measured points (configs/mock-points.toml)
    assert main(["invariants"]) == 0
    out = capsys.readouterr().out
    assert "switches at its own points" in out
    # safety's measured 2 mm point, as configured (1.658 Hz computed)
    sw = load_config(None).controller.switching
    at_2mm = sw.safety_by_amplitude_hz[sw.amplitudes_m.index(0.002)]
    assert f"{at_2mm[0]:.3f}" in out and "2 mm" in out
    assert main(["invariants", "--set", 'controller.switching.source="computed"']) == 0
    assert "switches at its own points" not in capsys.readouterr().out  # computed: nothing to add


def test_bad_config_exits_non_zero_with_one_line():
    proc = run_rig("invariants", "--set", "plant.tyre.stiffness_n_m=-1")
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1
    assert "plant.tyre.stiffness_n_m" in lines[0] and "> 0" in lines[0]


def test_missing_config_file_exits_non_zero(tmp_path):
    proc = run_rig("invariants", "--config", str(tmp_path / "none.toml"))
    assert proc.returncode == 2
    assert "file not found" in proc.stderr


@pytest.mark.timeout(300)
def test_compile_leaves_numba_caches_for_every_cached_kernel(tmp_path):
    # make setup runs it: the first session then starts without compiling the plant, the sensor
    # chain, the filter bank and the estimators. Into an empty cache directory here, so the test
    # sees what this command cached, not what earlier tests did
    import os

    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    proc = subprocess.run([sys.executable, "-m", "rig.cli", "compile"], capture_output=True, text=True, cwd=REPO,
                          timeout=280, env=env)
    assert proc.returncode == 0, proc.stderr
    assert "kernels compiled and cached" in proc.stdout
    cached = {p.name.split(".")[0] for p in (tmp_path / "cache").rglob("*.nbi")}
    assert {"plant_kernel", "sensors", "band_energy", "zero_crossing", "sogi_fll", "notch", "sine_fit",
            "fft_peak", "policy", "iso2631"} <= cached, cached


# every benchmark once, two 8 s sessions among them: 80 s on a 2 GHz 2-core VM with numba's cache warm, and
# past the suite's 120 s with it cold (a clean clone compiles every kernel variant first)
@pytest.mark.timeout(400)
def test_bench_quick_writes_json_and_the_markdown_table(tmp_path, capsys):
    out = tmp_path / "bench.json"
    doc = tmp_path / "benchmarks.md"
    assert main(["bench", "--quick", "--seed", "3", "--json", str(out), "--markdown", str(doc)]) == 0
    result = json.loads(out.read_text())
    by_name = {b["benchmark"]: b for b in result["benchmarks"]}
    assert set(by_name) == {"plant_lockstep", "identifiers", "estimators", "closed_loop", "campaign", "batch", "daq",
                            "realtime", "recording"}
    assert "skipped" in by_name["batch"]  # (full runs only: its parallel kernels compile for 50 s cold)
    plant = by_name["plant_lockstep"]
    assert plant["benchmark"] == "plant_lockstep"
    kinds = {r["kind"] for r in plant["rows"]}
    assert kinds == ({"kernel", "peer", "baseline"} if plant_lsoda.available() else {"kernel", "baseline"})
    for row in plant["rows"]:
        assert set(row["error"]) == {"a_body", "defl_susp", "defl_tyre"}
        # every implementation integrates the same model: all agree with the reference
        assert max(row["error"].values()) < 0.01
    if plant["peer"] is not None:  # compared at equal accuracy: the peer's tolerance is the loosest as accurate
        default = next(r for r in plant["rows"] if r["kind"] == "kernel" and r["substeps"] == plant["default_substeps"])
        peer = next(r for r in plant["rows"] if r["kind"] == "peer")
        looser = [t for t in peer["tolerance_sweep"] if t["rtol"] > peer["rtol"]]
        assert max(peer["error"].values()) <= max(default["error"].values())
        assert all(max(t["error"].values()) > max(default["error"].values()) for t in looser)
        assert peer["repeats"] == default["repeats"] >= 3  # timed interleaved, as often
    ident = by_name["identifiers"]
    assert {r["identifier"] for r in ident["rows"]} == {"zero_crossing", "sogi_fll", "notch", "sine_fit", "fft"}
    for r in ident["rows"]:
        assert r["false_switches_20s"]["with_hysteresis"] <= r["false_switches_20s"]["without"]
        assert r["us_per_sample"] > 0
    assert ident["closed_loop"]["loop, zero_crossing"]["realtime_factor"] > 0
    est = by_name["estimators"]
    for r in est["rows"]:
        for a in r["accuracy"]:
            # against the bound of the estimator's own span, which no estimator can beat
            assert a["span_samples"] > 0 and a["rmse_over_crlb"] > 0
            assert a["below_the_bound"] == (a["rmse_over_crlb"] < 1.0)
        assert r["steps"]["cases"] > 0 and r["steps_fixed_grid"]["cases"] > 0
    # the steps also run on a grid drawn from the seed (each seed a grid nobody tuned on)
    assert est["seed"] == 3 and all(0.5 <= f <= 20.0 for f in est["drawn_grid_hz"])
    assert est["drawn_grid_hz"] != est["fixed_grid_hz"]
    loop = by_name["closed_loop"]
    assert loop["ours"]["realtime_factor"] > 0 and loop["baseline"]["realtime_factor"] > 0
    same = loop["ours_on_the_baseline_segment"]  # compared on the same seconds of input
    assert same["simulated_s"] == loop["baseline"]["simulated_s"]
    assert loop["speedup"] == pytest.approx(same["realtime_factor"] / loop["baseline"]["realtime_factor"])
    if loop["peer"] is not None:  # the compiled peer runs the same closed loop: timed as often, and it agrees
        peer = loop["peer"]
        assert peer["repeats"] == loop["ours"]["repeats"] >= 3
        assert peer["switches"] >= 1
        if peer["same_switch_samples"]:  # then the two integrations agree as the plant row's errors do
            assert max(peer["rms_difference_over_rms"].values()) < 0.01, peer["rms_difference_over_rms"]
    sim = loop["rig_sim"]  # the README's figure: a whole default session, its file written
    assert sim["simulated_s"] > loop["ours"]["simulated_s"] and sim["file_bytes"] > 0
    camp = by_name["campaign"]  # both worker counts timed as often, end to end no shorter than the task phase
    for jobs in ("1", "2"):
        assert len(camp["end_to_end_s"][jobs]) == len(camp["task_phase_s"][jobs]) == camp["repetitions"]
        assert min(camp["end_to_end_s"][jobs]) > max(camp["task_phase_s"][jobs])
    daq = by_name["daq"]
    assert daq["logger"]["whole_chunks"]["rows_kept"] == daq["logger"]["whole_chunks"]["rows_sent"]
    rg = daq["ring"]
    assert set(rg["paced"]) == {"ring", "queue", "pipe", "shm+lock"}
    for kind, v in rg["paced"].items():  # paced, every transport delivers every block to the polling consumer
        assert v["lost"] == 0 and v["delivered"] == v["messages"] > 0, kind
        assert v["push_p50_us"] <= v["push_p99_us"] <= v["push_max_us"], kind
    # a consumer that stalls: what the pipe's non-blocking producer drops is all it loses, the queue loses nothing
    stall = rg["consumer_stall"]
    assert stall["pipe"]["lost"] == stall["pipe"]["dropped_by_producer"]
    assert stall["queue"]["lost"] == 0
    assert all(r["frames_per_s"] > 0 for r in daq["reader"])
    rt = by_name["realtime"]
    for name, runs in rt["runs"].items():
        for r in runs:  # what the devices see spans the loop's own latency: less would be a clock bug
            assert r["fault"] is None, (name, r["fault"])
            assert r["device_latency_ms"]["p50_ms"] / 1e3 >= r["loop_latency_s"]["p50"], name
            assert 0 < r["tick_cpu_s"]["p50"] <= r["tick_cpu_s"]["p99"]
            # a tick's CPU before its commands went out is part of the whole tick's
            assert 0 < r["tick_cpu_to_command_s"]["p50"] <= r["tick_cpu_s"]["p50"], name
    rec = by_name["recording"]
    for x in (rec["ours"], rec["baseline"]):  # the SDK's own figures of both files, before and after optimising
        assert x["optimize_error"] is None and x["lower_bound"] > 0 and x["chunks_optimized"] <= x["chunks"]
    assert rec["ours"]["chunks"] < rec["baseline"]["chunks"]
    # one table: every benchmark with its baseline from this run
    summary = result["summary"]
    assert {r["benchmark"] for r in summary} >= {"plant alone, lockstep", "closed loop, lockstep", "real-time loop",
                                                  "viewer role", "logger, 16 ch x 10 kHz SWMR",
                                                  "ring between processes", "identifier sine_fit"}
    assert all(r["ours"] is not None for r in summary)
    # every row has its baseline, or says why it has none
    assert all(r["baseline_name"] for r in summary), [r["measure"] for r in summary if not r["baseline_name"]]
    text = doc.read_text()
    assert "## Machine" in text and f"{result['machine']['cpus']} logical CPUs" in text
    assert text.count("\n| ") == len(summary) + 1  # the header and a row per benchmark
    output = capsys.readouterr().out
    assert "x real time" in output and "every benchmark beside its baseline" in output
