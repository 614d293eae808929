"""`rig campaign`: a spec's tasks run once each, on local processes or Dask, resume, and bad specs are
refused before anything runs."""

from __future__ import annotations

import math
import os
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from rig.campaign import SpecError, load_spec, run_campaign
from rig.cli import main

CONFIGS = Path(__file__).resolve().parent.parent / "configs"


def write_spec(tmp_path: Path, body: str, name: str = "spec.toml") -> Path:
    path = tmp_path / name
    path.write_text(f'[campaign]\nname = "t"\nbase = "{CONFIGS / "mock.toml"}"\nprofile = "road"\n'
                    f"duration_s = 2.0\n{body}")
    return path


SMALL = '''strategies = ["adaptive", "min"]
metrics = ["rms_dynamic_tyre_load_n", "weighted_rms_m_s2", "switches"]
[[campaign.axis]]
key = "plant.sprung_mass_kg"
values = [330.0, 400.0]
'''


def table(out: Path):
    return pq.read_table(out / "results.parquet").sort_by("task")


@pytest.mark.timeout(300)
def test_a_campaign_runs_each_task_once_and_resumes(tmp_path):
    spec = load_spec(write_spec(tmp_path, SMALL))
    assert len(spec.tasks) == 4
    first = run_campaign(spec, tmp_path / "out", jobs=2)
    assert (first.ran, first.cached, first.failed) == (4, 0, 0)
    t = table(tmp_path / "out")
    assert t.num_rows == 4 and set(t.column("strategy").to_pylist()) == {"adaptive", "min"}
    assert sorted(set(t.column("plant.sprung_mass_kg").to_pylist())) == [330.0, 400.0]
    assert all(math.isfinite(v) and v > 0 for v in t.column("rms_dynamic_tyre_load_n").to_pylist())
    assert t.column("switches").to_pylist().count(0.0) >= 2  # fixed min never switches
    assert (tmp_path / "out" / "summary.md").read_text().startswith("# Campaign t")
    # interrupted: two tasks' results never written; the rerun runs just those, and the table is the same
    cached = sorted((tmp_path / "out" / "tasks").glob("*.json"))
    for path in cached[:2]:
        path.unlink()
    again = run_campaign(spec, tmp_path / "out", jobs=2)
    assert (again.ran, again.cached) == (2, 2)
    assert table(tmp_path / "out").equals(t)


@pytest.mark.timeout(300)
def test_a_campaign_killed_half_way_reruns_only_what_is_missing(tmp_path):
    """`rig campaign` killed (SIGKILL, its workers with it) while tasks are completing: the rerun
    runs exactly the tasks whose results were not written, and the table is the one an
    uninterrupted campaign writes."""
    import signal
    import subprocess
    import sys
    import time

    body = SMALL.replace("values = [330.0, 400.0]", "values = [300.0, 330.0, 360.0, 400.0, 430.0, 460.0]")
    path = write_spec(tmp_path, body)
    path.write_text(path.read_text().replace("duration_s = 2.0", "duration_s = 40.0"))  # tasks long enough to kill
    spec = load_spec(path)
    total = len(spec.tasks)
    out = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "rig.cli", "campaign", str(path), "--out", str(out), "--jobs", "1"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 240.0  # a cold numba cache compiles first
        while len(list((out / "tasks").glob("*.json"))) < 3 and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.005)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    done_before = len(list((out / "tasks").glob("*.json")))
    assert 0 < done_before < total, "the kill came before or after every task: nothing was tested"
    assert not (out / "results.parquet").exists()
    resumed = run_campaign(spec, out, jobs=1)
    assert (resumed.ran, resumed.cached, resumed.failed) == (total - done_before, done_before, 0)
    whole = run_campaign(spec, tmp_path / "whole", jobs=1)
    assert whole.ran == total
    assert table(out).equals(table(tmp_path / "whole"))


@pytest.mark.timeout(300)
@pytest.mark.parametrize(("executor", "how"), [("local", "SIGTERM"), ("dask", "SIGTERM"), ("dask", "Ctrl-C")])
def test_a_campaign_ended_by_sigterm_leaves_nothing_in_tmp(tmp_path, executor, how):
    """`kill PID` (SIGTERM to the campaign's own process) ends it as Ctrl-C does: exit 130, the
    executor closed, and nothing of its own left in $TMPDIR (a Dask cluster's scratch space, the
    process pool's pymp directory: both stayed when the kill ended the process outright). Ctrl-C
    (SIGINT to the whole process group) on a Dask campaign says so in a few lines: its workers
    printed about 70 lines of their own tracebacks."""
    import signal
    import subprocess
    import sys
    import time

    if executor == "dask":
        try:
            import distributed  # noqa: F401
        except ImportError:
            if os.environ.get("RIG_REQUIRE_DASK"):
                pytest.fail("dask[distributed] is required here (pip install '.[dask]')")
            pytest.skip("dask[distributed] not installed")
    body = SMALL.replace("values = [330.0, 400.0]", "values = [300.0, 330.0, 360.0, 400.0, 430.0, 460.0]")
    path = write_spec(tmp_path, body)
    # tasks of about 0.3 s: the campaign is still running its tasks when the signal comes (with
    # 40 s sessions, 50 ms each, it had once finished them and was closing the cluster)
    path.write_text(path.read_text().replace("duration_s = 2.0", "duration_s = 240.0"))
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    out = tmp_path / "out"
    def as_from_a_terminal():
        # an ignored SIGINT is inherited, and Python then keeps it ignored: a suite started as a
        # background job of a shell without job control runs with SIGINT ignored (the campaign then
        # ran to its end)
        signal.signal(signal.SIGINT, signal.SIG_DFL)

    proc = subprocess.Popen([sys.executable, "-m", "rig.cli", "campaign", str(path), "--out", str(out), "--jobs", "2",
                             "--executor", executor], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "TMPDIR": str(tmp)}, start_new_session=True,
                            preexec_fn=as_from_a_terminal)
    try:
        deadline = time.monotonic() + 240.0  # a cold numba cache compiles first
        while not list((out / "tasks").glob("*.json")) and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.005)
        if how == "SIGTERM":
            proc.send_signal(signal.SIGTERM)
        else:  # what a terminal's Ctrl-C does: SIGINT to every process of the group
            os.killpg(proc.pid, signal.SIGINT)
        stdout, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)
    done = len(list((out / "tasks").glob("*.json")))
    assert done < 12, "the signal came after every task had run: nothing was tested"
    assert proc.returncode == 130, err
    assert sorted(p.name for p in tmp.iterdir()) == []
    # the workers' own Ctrl-C tracebacks end in KeyboardInterrupt; the campaign's one line says it,
    # without the workers' warnings of the tasks it cancelled, and says what a rerun will do
    assert "KeyboardInterrupt" not in err and "CancelledError" not in err, err
    assert f"interrupted: {done} of 12 tasks have their results in {out / 'tasks'}; the same command again runs only" \
        in " ".join(stdout.split()), stdout


# what the spec's check cannot foresee: bump stops 0.2 mm away under an 8 Hz, 10 mm input, so stiff
# (1e14 N/m^2) that the RK4 step diverges once the wheel reaches them (the check judges the linear
# modes, the default's); the default stops (2e8) on the same input run
NEAR_STOPS = ('"plant.bump_stops.compression_gap_m=0.0002", "plant.bump_stops.rebound_gap_m=0.0002", '
              '"plant.friction.coulomb_n=0", "plant.friction.stribeck_n=0", "profile.frequencies_hz=[8.0]", '
              '"profile.amplitude_m=0.01"')


@pytest.mark.timeout(300)
def test_a_failing_task_is_recorded_and_the_campaign_goes_on(tmp_path, capsys):
    axis = SMALL.replace('key = "plant.sprung_mass_kg"\nvalues = [330.0, 400.0]',
                         'key = "plant.bump_stops.coefficient_n_m2"\nvalues = [2.0e8, 1.0e14]')
    spec = write_spec(tmp_path, f"set = [{NEAR_STOPS}]\n" + axis)
    spec.write_text(spec.read_text().replace('profile = "road"', 'profile = "stepped"'))
    assert main(["campaign", str(spec), "--out", str(tmp_path / "out"), "--jobs", "1"]) == 1
    assert "2 failed" in capsys.readouterr().out
    rows = table(tmp_path / "out").to_pylist()
    for r in rows:
        if r["plant.bump_stops.coefficient_n_m2"] == 2.0e8:
            assert r["error"] == "" and r["rms_dynamic_tyre_load_n"] > 0
        else:
            assert r["error"].startswith("FloatingPointError: the session diverged: ") and " from t = " in r["error"]
            assert math.isnan(r["rms_dynamic_tyre_load_n"])
    assert "Failed tasks" in (tmp_path / "out" / "summary.md").read_text()
    assert len(list((tmp_path / "out" / "tasks").glob("*.json"))) == 2  # failures are not cached


def test_run_task_records_an_error_instead_of_raising(tmp_path):
    from rig.campaign import Task, run_task

    spec = load_spec(write_spec(tmp_path, SMALL))
    result = run_task((spec, Task(spec.tasks[0].overrides, "fixed:7", "zero_crossing")))
    assert result["error"] and all(math.isnan(v) for v in result["metrics"].values())


@pytest.mark.parametrize(("body", "expected"), [
    ('[[campaign.axis]]\nkey = "plant.no_such_key"\nvalues = [1.0]\n', "axis 'plant.no_such_key'"),
    ('[[campaign.axis]]\nkey = "plant.sprung_mass_kg"\nvalues = []\n', "values: a non-empty list"),
    ('[[campaign.axis]]\nkey = "plant.sprung_mass_kg"\nvalues = [-5.0]\n', "axis 'plant.sprung_mass_kg'"),
    ('[[campaign.axis]]\nkey = "plant.sprung_mass_kg"\nrange = { start = 1.0, num = 3 }\n', "range = {start"),
    ('strategies = ["fuzzy"]\n', "strategies: 'fuzzy'"),
    ('metrics = ["speed"]\n', "metrics: 'speed'"),
    ('colour = "red"\n', "colour: unknown entry"),
    ('identifiers = ["zero_crosing"]\n', "identifiers: 'zero_crosing'"),
    ('strategies = ["fixed:abc"]\n', "strategies: 'fixed:abc'"),
    ('strategies = ["min", "min"]\n', "strategies: a value given twice"),
    ('strategies = "adaptive"\n', "strategies: must be a list"),
    ('[[campaign.axis]]\nkey = "plant.sprung_mass_kg"\nvaules = [300.0]\n', "unknown entry 'vaules'"),
    ('[[campaign.axis]]\nkey = "plant.sprung_mass_kg"\nrange = { start = 1.0, stop = 2.0, num = 3, step = 1 }\n',
     "range: unknown entry 'step'"),
    ('[[campaign.axis]]\nkey = "plant.sprung_mass_kg"\nvalues = [300.0, 300.0]\n', "a value given twice"),
    ('axis = { key = "plant.sprung_mass_kg", values = [300.0] }\n', "axis: must be a list"),
    # from a review: each message says what is wrong in the spec's own words
    ('[[campaign.axis]]\nkey = "plant.sprung_mass_kg"\nrandom = { low = 400.0, high = 300.0, n = 3 }\n',
     "random: low must be below high, got low = 400.0, high = 300.0"),
    ('duraton_s = 2.0\n', "duraton_s: unknown entry of [campaign]; expected some of axis, base,"),
    ('[[campaign.axis]]\nkey = "plant.sprung_mass_kg"\nvalues = [300.0]\n[[campaign.axis]]\n'
     'key = "plant.sprung_mass_kg"\nvalues = [400.0]\n', "axis 'plant.sprung_mass_kg': two axes name this key"),
    ('set = ["plant.sprung_mass_kg=-1.0"]\n', "set 'plant.sprung_mass_kg': expected a value > 0"),
    # from a second review: a misspelt table was dropped silently, a list-valued axis raised a TypeError
    ('[campain]\nseed = 3\n', "campain: unknown top-level entry; a spec is one [campaign] table"),
    ('[[campaign.axis]]\nkey = "profile.frequencies_hz"\nvalues = [[1.0, 2.0], [3.0, 4.0]]\n',
     "axis 'profile.frequencies_hz': values: numbers, strings or booleans"),
    # a whole section as an axis was named as a `set` entry
    ('[[campaign.axis]]\nkey = "plant"\nvalues = [300.0]\n', "axis 'plant': key: a section and a name"),
    ('[[campaign.axis]]\nkey = "plant."\nvalues = [300.0]\n', "axis 'plant.': key: a section and a name"),
    ('[[campaign.axis]]\nkey = "plant.tyre"\nvalues = [300.0]\n',
     "axis 'plant.tyre': expected a table, got 300.0 ('plant.tyre' is a section: an axis is one of its keys"),
    # (a second review: an unknown section was named as a `set` entry, without the axis)
    ('[[campaign.axis]]\nkey = "campaign.seed"\nvalues = [1]\n', "axis 'campaign.seed': unknown section"),
])
def test_bad_specs_are_refused_before_anything_runs(tmp_path, capsys, body, expected):
    spec = write_spec(tmp_path, body)
    with pytest.raises(SpecError, match="spec.toml"):
        load_spec(spec)
    assert main(["campaign", str(spec), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "spec.toml" in err and expected in err
    assert not (tmp_path / "out").exists()


@pytest.mark.timeout(600)
def test_dask_local_cluster_gives_the_local_table_row_for_row(tmp_path, monkeypatch):
    """Issue 15: a Dask LocalCluster campaign gives the local executor's table row for row, and
    leaves no scratch space behind (Dask's default is a dask-scratch-space under $TMPDIR)."""
    try:
        import distributed  # noqa: F401
    except ImportError:
        if os.environ.get("RIG_REQUIRE_DASK"):  # CI installs it (.ci/run): missing there is a failure
            pytest.fail("dask[distributed] is required here (pip install '.[dask]')")
        pytest.skip("dask[distributed] not installed")
    import tempfile

    tmp = tmp_path / "tmp"
    tmp.mkdir()
    monkeypatch.setenv("TMPDIR", str(tmp))
    monkeypatch.setattr(tempfile, "tempdir", None)  # read TMPDIR again
    spec = load_spec(write_spec(tmp_path, SMALL))
    run_campaign(spec, tmp_path / "local", jobs=2)
    result = run_campaign(spec, tmp_path / "dask", executor="dask", jobs=2)
    assert result.ran == 4 and result.failed == 0
    assert table(tmp_path / "dask").equals(table(tmp_path / "local"))
    # (multiprocessing's own directory goes when this interpreter exits)
    assert [p.name for p in tmp.iterdir() if not p.name.startswith(("pymp-", "rig-mp-"))] == []


def test_the_shipped_specs_load():
    import warnings

    from rig.config import CalibrationWarning

    for name in ("sensitivity", "road", "robustness"):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", CalibrationWarning)
            spec = load_spec(CONFIGS / "campaigns" / f"{name}.toml")
        assert spec.tasks
        calibration = [str(w.message) for w in caught if issubclass(w.category, CalibrationWarning)]
        # sensitivity and robustness drift the plant on purpose under the nominal plant's measured
        # points: said once for the campaign (not per task); the road campaign keeps the nominal plant
        drifted = {"sensitivity": "44 of 90", "robustness": "2 of 3"}.get(name)
        if drifted:
            assert len(calibration) == 1 and f"{drifted} axis combinations" in calibration[0], calibration
        else:
            assert not calibration, calibration
    assert len(set(spec.keys)) == len(spec.keys)  # every case of the matrix has a cache key of its own


MATRIX = """[campaign]
name = "m"
base = "{base}"
[campaign.matrix]
seed = 11
frequencies = 3
amplitudes_mm = [2.0]
criteria = ["safety"]
settle_s = 4.0
measure_s = 1.5
"""


@pytest.mark.timeout(300)
def test_the_matrix_as_a_campaign_judges_every_case_as_rig_robustness_does(tmp_path):
    """The same seed, frequencies, amplitudes and criterion: the campaign's cases are the matrix's,
    and each gets the same figures (both run the same two-step sessions)."""
    from rig import robustness as rb
    from rig.config import load_config

    path = tmp_path / "m.toml"
    path.write_text(MATRIX.format(base=CONFIGS / "mock.toml"))
    spec = load_spec(path)
    result = run_campaign(spec, tmp_path / "out", jobs=2)
    assert result.failed == 0
    _, cases = rb.run_matrix(load_config(CONFIGS / "mock.toml"),
                             rb.MatrixSpec(criteria=("safety",), amplitudes_m=(0.002,), n_frequencies=3, seed=11,
                                           settle_s=4.0, measure_s=1.5), jobs=2)
    ours = {(r["matrix.f1_hz"], r["matrix.f2_hz"]): r for r in result.rows}
    assert set(ours) == {(c.case.f1_hz, c.case.f2_hz) for c in cases} and len(ours) >= 2
    for c in cases:
        r = ours[(c.case.f1_hz, c.case.f2_hz)]
        assert r["right_fraction"] == c.right_fraction
        assert r["switches_after_settling"] == c.switches
        assert r["gain_over_envelope"] == pytest.approx(c.gain_ratio, rel=1e-12)
        assert r["passed"] == float(c.passed)
    assert "## The matrix" in (tmp_path / "out" / "summary.md").read_text()
    # the matrix's own settings are part of each case's cache key: changed, nothing is answered from the cache
    path.write_text(MATRIX.format(base=CONFIGS / "mock.toml").replace("settle_s = 4.0", "settle_s = 3.0"))
    assert not set(load_spec(path).keys) & set(spec.keys)


def test_a_metric_added_to_the_spec_reruns_the_tasks_cached_without_it(tmp_path):
    spec = load_spec(write_spec(tmp_path, SMALL))
    run_campaign(spec, tmp_path / "out", jobs=1)
    more = load_spec(write_spec(tmp_path, SMALL.replace('"switches"]', '"switches", "mtvv_m_s2"]')))
    again = run_campaign(more, tmp_path / "out", jobs=1)
    assert (again.ran, again.cached) == (4, 0)
    assert "mtvv_m_s2" in table(tmp_path / "out").column_names
    fewer = load_spec(write_spec(tmp_path, SMALL.replace('metrics = ["rms_dynamic_tyre_load_n", "weighted_rms_m_s2", '
                                                         '"switches"]', 'metrics = ["switches"]')))
    last = run_campaign(fewer, tmp_path / "out", jobs=1)
    assert (last.ran, last.cached) == (0, 4)
    assert "weighted_rms_m_s2" not in table(tmp_path / "out").column_names  # the table has what the spec asks


def test_the_cache_key_changes_with_the_code():
    from rig import campaign

    assert campaign.code_version().startswith(campaign.software_version() + "+")


def test_a_matrix_spec_with_bad_entries_is_refused(tmp_path):
    for body, expected in ((MATRIX.replace("frequencies = 3", "frequencies = 1"), "matrix.frequencies"),
                           (MATRIX.replace("frequencies = 3", "frequencies = 3.9"), "matrix.frequencies"),
                           (MATRIX.replace("settle_s = 4.0", "settle_s = nan"), "matrix.settle_s"),
                           (MATRIX.replace("amplitudes_mm = [2.0]", "amplitudes_mm = [5000.0]"), "stroke"),
                           (MATRIX.replace('criteria = ["safety"]', "criteria = []"), "matrix.criteria"),
                           (MATRIX.replace('criteria = ["safety"]', 'criteria = "safety"'), "matrix.criteria"),
                           (MATRIX.replace("measure_s = 1.5", "measure_s = 1.5\nf_hi_hz = 1e6"), "f_hi_hz"),
                           (MATRIX.replace('criteria = ["safety"]', 'criteria = ["speed"]'), "matrix.criteria"),
                           (MATRIX.replace("seed = 11", "seed = 11\nspread = true"), "matrix.spread"),
                           (MATRIX.replace('name = "m"', 'name = "m"\nstrategies = ["min"]'), "strategies")):
        path = tmp_path / "bad.toml"
        path.write_text(body.format(base=CONFIGS / "mock.toml"))
        with pytest.raises(SpecError, match=expected.replace(".", r"\.")):
            load_spec(path)


def _worker_state(_) -> dict:
    """In a worker, before it runs anything: which of a session's kernels it already has compiled,
    and whether the heap it inherited is frozen (its collections do not scan it)."""
    import gc

    from hil import plant_kernel
    from rig import closed_loop

    # the kernels Python calls: the closed loop (plant, sensors and controller in one) and the plant
    # under a fixed command
    return {"plant": len(plant_kernel.plant_step.overloads) > 0,
            "controller": len(closed_loop.run_closed_loop.overloads) > 0, "frozen": gc.get_freeze_count() > 0}


@pytest.mark.timeout(300)
def test_local_workers_start_with_the_kernels_loaded():
    """The local executor's workers are forked from a server that loaded a session's kernels once
    (rig.campaign_pool): none of them loads or compiles them again."""
    from rig.campaign import make_executor

    ex, close = make_executor("local", 2)
    try:
        states = list(ex.map(_worker_state, range(4)))
    finally:
        close()
    assert all(s == {"plant": True, "controller": True, "frozen": True} for s in states), states


def _start_campaign(tmp_path: Path, n_values: int, duration_s: float, jobs: int = 2, env: dict | None = None):
    """`rig campaign` in its own process on n_values x 2 tasks; (process, out, total tasks) once three
    results are on disk (what a kill half-way needs)."""
    import subprocess
    import sys
    import time

    body = SMALL.replace("values = [330.0, 400.0]", f"range = {{ start = 300.0, stop = 440.0, num = {n_values} }}")
    path = write_spec(tmp_path, body)
    path.write_text(path.read_text().replace("duration_s = 2.0", f"duration_s = {duration_s}"))
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "rig.cli", "campaign", str(path), "--out", str(out), "--jobs",
                             str(jobs)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, **(env or {})})
    deadline = time.monotonic() + 240.0  # a cold numba cache compiles first
    while len(list((out / "tasks").glob("*.json"))) < 3 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.005)
    return proc, out, 2 * n_values


@pytest.mark.timeout(300)
def test_a_campaign_killed_outright_leaves_no_process_behind(tmp_path, monkeypatch):
    """SIGKILL of `rig campaign` alone (not its process group): its fork server, workers and
    resource tracker end by themselves (the workers watch the campaign's process); its scratch
    directory, which nothing could remove, the next campaign removes."""
    import signal
    import tempfile
    import time

    import psutil

    from rig.fork_server import remove_stale_scratch

    tmp = tmp_path / "tmp"
    tmp.mkdir()
    proc, out, total = _start_campaign(tmp_path, 40, 40.0, env={"TMPDIR": str(tmp)})
    descendants = []
    try:
        assert proc.poll() is None, "the campaign ended before the kill: nothing was tested"
        descendants = psutil.Process(proc.pid).children(recursive=True)
        assert len(descendants) >= 3  # the fork server, two workers (and the resource tracker)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)

        def running():
            try:
                return [p.pid for p in descendants if p.is_running() and p.status() != psutil.STATUS_ZOMBIE]
            except psutil.NoSuchProcess:
                return running()

        deadline = time.monotonic() + 20.0
        while running():
            assert time.monotonic() < deadline, f"still running 20 s after the kill: {running()}"
            time.sleep(0.05)
    finally:
        for p in descendants:  # orphans are no longer this test's children: by the pids taken
            try:
                p.kill()
            except psutil.NoSuchProcess:
                pass
    assert 0 < len(list((out / "tasks").glob("*.json"))) < total
    left = [p.name for p in tmp.iterdir()]
    assert len(left) == 1 and left[0].startswith(f"rig-mp-{proc.pid}-"), left
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    assert remove_stale_scratch() == 1 and not any(tmp.iterdir())


@pytest.mark.timeout(300)
def test_a_lost_local_worker_is_replaced_and_its_tasks_run_again(tmp_path):
    """A worker killed while the campaign runs (as the OOM killer would): every task still in its pool
    runs again in new workers, none is recorded as failed, and the table is complete."""
    import signal

    import psutil

    proc, out, total = _start_campaign(tmp_path, 40, 40.0)
    try:
        assert proc.poll() is None, "the campaign ended before the kill: nothing was tested"
        campaign = psutil.Process(proc.pid)
        # the workers are the fork server's children (the campaign's grandchildren)
        workers = [p for p in campaign.children(recursive=True) if p.ppid() != proc.pid]
        assert workers, "no worker found"
        workers[0].send_signal(signal.SIGKILL)
        stdout, stderr = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, stderr
    assert "lost their worker process" in stderr and "again in new workers" in stderr
    rows = table(out).to_pylist()
    assert len(rows) == total and all(r["error"] == "" for r in rows)
    assert f"{total} tasks ran, 0 were done already, 0 failed" in stdout.replace("\n", " ")


@pytest.mark.timeout(300)
def test_a_campaign_whose_every_task_fails_still_writes_its_summary(tmp_path):
    """Every task fails (its sessions diverge on bump stops too stiff for the step, see the test
    above): the table and summary.md list the errors, no plot is drawn of nothing, and the command
    says so and exits 1."""
    spec = write_spec(tmp_path, f'set = [{NEAR_STOPS}, "plant.bump_stops.coefficient_n_m2=1.0e14"]\n' + SMALL)
    spec.write_text(spec.read_text().replace('profile = "road"', 'profile = "stepped"'))
    assert main(["campaign", str(spec), "--out", str(tmp_path / "out"), "--jobs", "1"]) == 1
    rows = table(tmp_path / "out").to_pylist()
    assert rows and all("the session diverged" in r["error"] for r in rows)
    summary = (tmp_path / "out" / "summary.md").read_text()
    assert "Failed tasks" in summary and ".png" not in summary


def test_an_envelope_of_zero_is_matched_only_by_zero(tmp_path):
    """A fixed setting whose metric is 0 (no travel at a wheel that never moves): the ratio is 1 for
    a 0 and infinite for anything more, not NaN (which the summary would drop as a failed task)."""
    from rig.campaign import ENVELOPE, add_envelope_ratios

    metric = "rms_dynamic_tyre_load_n"
    spec = load_spec(write_spec(tmp_path, f'strategies = ["adaptive", "min", "max"]\nmetrics = ["{metric}"]\n'
                                '[[campaign.axis]]\nkey = "plant.sprung_mass_kg"\nvalues = [330.0, 400.0]\n'))
    values = {(330.0, "min"): 0.0, (330.0, "max"): 5.0, (330.0, "adaptive"): 0.0,
              (400.0, "min"): 0.0, (400.0, "max"): 0.0, (400.0, "adaptive"): 2.0}
    rows = [{"plant.sprung_mass_kg": m, "identifier": "zero_crossing", "strategy": s, "error": "", metric: v}
            for (m, s), v in values.items()]
    add_envelope_ratios(rows, spec)
    ratio = {(r["plant.sprung_mass_kg"], r["strategy"]): r[metric + ENVELOPE] for r in rows}
    assert ratio[330.0, "adaptive"] == 1.0 and ratio[330.0, "max"] == math.inf
    assert ratio[400.0, "adaptive"] == math.inf and ratio[400.0, "min"] == 1.0


def test_a_matrix_beyond_the_calibrated_amplitudes_is_warned_of(tmp_path):
    """From a review: a matrix at 7 mm ran without a word, though the points are calibrated at 1-5 mm
    (the 5 mm set serves there); rig robustness notes it, and so does the campaign's spec."""
    import warnings

    from rig.config import CalibrationWarning

    path = tmp_path / "m.toml"
    spec = MATRIX.format(base=CONFIGS / "mock.toml")
    path.write_text(spec.replace("amplitudes_mm = [2.0]", "amplitudes_mm = [2.0, 7.0]"))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", CalibrationWarning)
        load_spec(path)
    messages = [str(w.message) for w in caught if issubclass(w.category, CalibrationWarning)]
    assert any("matrix.amplitudes_mm 7 mm beyond" in m and "1-5 mm" in m for m in messages), messages
    assert not any("2 mm" in m for m in messages)


@pytest.mark.timeout(300)
def test_what_a_task_is_sent_does_not_grow_with_the_campaign(tmp_path, monkeypatch):
    """Each submission carries its task and what every task shares, not the whole campaign: the
    main process's pickling must not grow with the square of the number of tasks."""
    import pickle
    from concurrent.futures import ThreadPoolExecutor

    import rig.campaign as campaign

    sizes: list[int] = []

    class Recording(ThreadPoolExecutor):
        def submit(self, fn, *args, **kwargs):
            sizes.append(len(pickle.dumps(args)))
            return super().submit(fn, *args, **kwargs)

    def recording_executor(kind, jobs, scheduler=None):
        ex = Recording(1)
        return ex, lambda: ex.shutdown(wait=True)

    monkeypatch.setattr(campaign, "make_executor", recording_executor)
    largest = {}
    for n in (2, 100):
        values = ", ".join(f"{330.0 + k:.1f}" for k in range(n))
        spec = load_spec(write_spec(tmp_path, SMALL.replace("[330.0, 400.0]", f"[{values}]"), f"spec{n}.toml"))
        sizes.clear()
        done = run_campaign(spec, tmp_path / f"out{n}", jobs=1)
        assert done.ran == 2 * n and done.failed == 0
        largest[n] = max(sizes)
    assert largest[100] < largest[2] + 256, largest


def test_a_task_resolves_to_the_configuration_its_key_was_computed_from():
    """Each worker resolves a configuration once and shares it between the tasks of one axis
    combination: what it hands out must be what the spec's check resolved and hashed."""
    from rig import campaign

    spec = load_spec(CONFIGS / "campaigns" / "sensitivity.toml")
    seen = {}
    for task in spec.tasks[:12]:
        config = campaign.resolve(spec, task)
        assert config.to_toml() == campaign.resolve(spec, task, quiet=False).to_toml()
        seen.setdefault(task.overrides, set()).add(id(config))
    assert all(len(ids) == 1 for ids in seen.values())  # shared, not resolved per strategy
    assert len({next(iter(ids)) for ids in seen.values()}) == len(seen)  # one per axis combination


def test_an_axis_combinations_tasks_go_to_a_worker_together():
    """Submissions group a combination's strategies and identifiers (one worker resolves its
    configuration once), no more than GROUP_MAX, every task exactly once; a matrix's cases one by one."""
    from rig import campaign

    spec = load_spec(CONFIGS / "campaigns" / "sensitivity.toml")
    pending = dict(zip(spec.keys, spec.tasks, strict=True))
    groups = campaign._groups(spec, pending)
    assert sorted(k for g in groups for k in g) == sorted(pending)
    assert all(1 <= len(g) <= campaign.GROUP_MAX for g in groups)
    for g in groups:
        assert len({campaign._axes_only(pending[k].overrides) for k in g}) == 1
    assert len(groups) < len(pending)  # (its combinations have more than one strategy)
    matrix = load_spec(CONFIGS / "campaigns" / "robustness.toml")
    some = dict(list(zip(matrix.keys, matrix.tasks, strict=True))[:20])
    assert campaign._groups(matrix, some) == [(k,) for k in some]


def test_tasks_in_a_broken_pool_run_again_however_often_it_breaks():
    """Retries count per task, by when it was running as its pool broke: three workers killed (the
    OOM killer) fail no task that was only queued or running beside them; a task that takes its
    worker down is given up, the last time run alone, and loses no other task."""
    from rig import campaign

    exc = RuntimeError("pool broke")
    rounds = []

    def three_outside_kills(pending, grouped):
        rounds.append((list(pending), grouped))
        keys = list(pending)
        if len(rounds) <= 3:  # each kill: the first one done, the next two running, the rest queued
            return {k: exc for k in keys[1:]}, set(keys[1:3])
        return {}, set()

    assert campaign._with_retries({f"t{i}": i for i in range(20)}, three_outside_kills) == {}
    assert [g for _, g in rounds] == [True, False, False, False]  # grouped first, retries one by one

    def a_killer(pending, grouped):  # the pool hands out in order, two workers: t3 takes its own down
        keys = list(pending)
        if "t3" not in keys:
            return {}, set()
        at = keys.index("t3")
        return {k: exc for k in keys[max(at - 1, 0):]}, set(keys[max(at - 1, 0):at + 2])

    given_up = campaign._with_retries({f"t{i}": i for i in range(8)}, a_killer)
    assert set(given_up) == {"t3"} and "the last time alone" in given_up["t3"]


def test_a_plant_the_integrator_cannot_step_is_refused(tmp_path):
    """A configuration whose fastest mode is beyond the RK4 step's stability is refused before
    anything runs (it diverged into NaN rows, counted as successes); a session that diverges all the
    same is a failed task (test_a_failing_task_is_recorded_and_the_campaign_goes_on)."""
    from rig.config import ConfigError, load_config

    with pytest.raises(ConfigError, match=r"plant.substeps: the wheel's mode .* raise plant.substeps to \d+"):
        load_config(None, ["plant.unsprung_mass_kg=0.01"])
    with pytest.raises(ConfigError, match="the damper's valve"):
        load_config(None, ["plant.damper.valve_time_constant_s=0.0001"])
    load_config(None, ["plant.unsprung_mass_kg=0.01", "plant.substeps=256"])  # stepped finely enough
    spec = tmp_path / "unstable.toml"
    spec.write_text(f'[campaign]\nbase = "{CONFIGS / "mock.toml"}"\nduration_s = 1.0\n'
                    '[[campaign.axis]]\nkey = "plant.tyre.stiffness_n_m"\nvalues = [2.9e5, 1.0e9]\n')
    with pytest.raises(SpecError, match=r"axes plant.tyre.stiffness_n_m = 1000000000.0: plant.substeps: the wheel's"):
        load_spec(spec)


def test_a_damaged_cached_result_is_run_again(tmp_path, capsys):
    spec = load_spec(write_spec(tmp_path, SMALL))
    first = run_campaign(spec, tmp_path / "out", jobs=1)
    before = table(tmp_path / "out")
    cached = sorted((tmp_path / "out" / "tasks").glob("*.json"))
    cached[0].write_text('{"metrics": {"rms_dyn')  # cut short
    cached[1].write_text("[]")
    again = run_campaign(spec, tmp_path / "out", jobs=1)
    assert again.ran == 2 and again.cached == first.ran - 2 and again.failed == 0
    assert "2 cached results" in capsys.readouterr().err
    assert table(tmp_path / "out").equals(before)  # the same table, the damaged results made again


def test_a_fixed_setting_runs_once_for_every_identifier(tmp_path):
    """min runs no identifier: its tasks of two identifiers share one key, run once, and fill both
    rows alike; adaptive runs once per identifier."""
    body = SMALL.replace('strategies = ["adaptive", "min"]',
                         'strategies = ["adaptive", "min"]\nidentifiers = ["zero_crossing", "sogi_fll"]')
    spec = load_spec(write_spec(tmp_path, body))
    assert len(spec.tasks) == 8 and len(set(spec.keys)) == 6
    ticks = []
    result = run_campaign(spec, tmp_path / "out", jobs=2, progress=lambda done, total: ticks.append((done, total)))
    assert result.failed == 0 and ticks[-1] == (8, 8)
    assert len(list((tmp_path / "out" / "tasks").glob("*.json"))) == 6
    rows = table(tmp_path / "out").to_pylist()
    assert len(rows) == 8
    for mass in (330.0, 400.0):
        fixed = [r for r in rows if r["strategy"] == "min" and r["plant.sprung_mass_kg"] == mass]
        assert {r["identifier"] for r in fixed} == {"zero_crossing", "sogi_fll"}
        assert fixed[0]["rms_dynamic_tyre_load_n"] == fixed[1]["rms_dynamic_tyre_load_n"]


def test_a_random_axis_keeps_its_draws_when_another_axis_changes(tmp_path):
    """Each random axis draws from its own stream (the spec's seed and its key): another axis's
    count does not move its values, and one more draw of its own keeps the ones before."""
    def spec(n_mass, n_friction):
        return load_spec(write_spec(tmp_path, f'''strategies = ["min"]
metrics = ["rms_dynamic_tyre_load_n"]
[[campaign.axis]]
key = "plant.sprung_mass_kg"
random = {{ low = 300.0, high = 430.0, n = {n_mass} }}
[[campaign.axis]]
key = "plant.friction.coulomb_n"
random = {{ low = 0.0, high = 140.0, n = {n_friction} }}
'''))

    a, b, c = spec(3, 4), spec(4, 4), spec(3, 5)
    friction = {s: next(x.values for x in s.axes if x.key == "plant.friction.coulomb_n") for s in (a, b, c)}
    mass = {s: next(x.values for x in s.axes if x.key == "plant.sprung_mass_kg") for s in (a, b, c)}
    assert friction[a] == friction[b] and mass[a] == mass[c]
    assert mass[b][:3] == mass[a] and friction[c][:4] == friction[a]
    assert set(a.keys) < set(b.keys)  # every task of the smaller campaign is one of the larger's


@pytest.mark.parametrize(("rate", "expected"), [
    (200.0, r"axes session.sample_rate_hz = 200.0: .* comfort metrics \(ISO 2631 W_k\) need at least 250 Hz"),
    (400.0, r"axes session.sample_rate_hz = 400.0: identifiers: sine_fit runs at 50 Hz and cannot track up to 25"),
    (50.0, r"axes session.sample_rate_hz = 50.0: plant.substeps: the vibrator's servo")])
def test_a_rate_every_task_would_fail_at_is_refused_before_anything_runs(tmp_path, rate, expected):
    body = SMALL.replace('strategies = ["adaptive", "min"]',
                         'strategies = ["adaptive", "min"]\nidentifiers = ["zero_crossing", "sine_fit"]')
    body = body.replace('key = "plant.sprung_mass_kg"\nvalues = [330.0, 400.0]',
                        f'key = "session.sample_rate_hz"\nvalues = [1000.0, {rate}]')
    with pytest.raises(SpecError, match=expected):
        load_spec(write_spec(tmp_path, body))


def test_a_rerun_with_fewer_metrics_leaves_no_plot_of_the_old_ones(tmp_path):
    out = tmp_path / "out"
    run_campaign(load_spec(write_spec(tmp_path, SMALL)), out, jobs=1)
    assert (out / "weighted_rms_m_s2.png").exists()
    (out / "notes.png").write_text("the user's own")  # not a name the campaign gives: kept
    fewer = SMALL.replace('metrics = ["rms_dynamic_tyre_load_n", "weighted_rms_m_s2", "switches"]',
                          'metrics = ["rms_dynamic_tyre_load_n"]')
    run_campaign(load_spec(write_spec(tmp_path, fewer)), out, jobs=1)
    assert sorted(p.name for p in out.glob("*.png")) == ["notes.png", "rms_dynamic_tyre_load_n.png"]
    assert "weighted_rms_m_s2" not in (out / "summary.md").read_text()


@pytest.mark.timeout(300)
def test_where_the_damper_made_no_difference_is_named(tmp_path, capsys):
    # from a review: a short session under heavy friction gave every strategy the same numbers, and
    # nothing said so. Required: the combinations where fixed minimum and maximum damping give the
    # same response metrics are named in summary.md and on stderr; where the damper acts, nothing is
    # said, even where the strategies run agree (a second review: adaptive equalled fixed minimum,
    # having never left it, and "the damper did not change the response" was said of a suspension
    # that maximum damping moved differently)
    body = SMALL.replace('key = "plant.sprung_mass_kg"\nvalues = [330.0, 400.0]',
                         'key = "plant.friction.coulomb_n"\nvalues = [70.0, 8000.0]')
    spec = write_spec(tmp_path, body.replace('["adaptive", "min"]', '["adaptive", "min", "max"]'))
    assert main(["campaign", str(spec), "--out", str(tmp_path / "out"), "--jobs", "1"]) == 0
    err = capsys.readouterr().err
    summary = (tmp_path / "out" / "summary.md").read_text()
    rows = table(tmp_path / "out").to_pylist()
    by = {(r["plant.friction.coulomb_n"], r["strategy"]): r["rms_dynamic_tyre_load_n"] for r in rows}
    assert by[(8000.0, "min")] == by[(8000.0, "max")]  # the case is what it claims
    assert len({by[(70.0, s)] for s in ("adaptive", "min", "max")}) == 3
    expected = ("On 1 of 2 axis combinations fixed minimum and fixed maximum damping gave the same "
                "rms_dynamic_tyre_load_n, weighted_rms_m_s2")
    assert expected in summary and "The first: plant.friction.coulomb_n = 8000.0." in summary
    assert expected in " ".join(err.split())
    # strategies that agree by construction (fixed:0 is minimum) say nothing of the damper
    agree = write_spec(tmp_path, body.replace('["adaptive", "min"]', '["min", "fixed:0"]'), "agree.toml")
    assert main(["campaign", str(agree), "--out", str(tmp_path / "agree"), "--jobs", "1"]) == 0
    rows = table(tmp_path / "agree").to_pylist()
    assert len({r["rms_dynamic_tyre_load_n"] for r in rows if r["plant.friction.coulomb_n"] == 70.0}) == 1
    assert "made no difference" not in (tmp_path / "agree" / "summary.md").read_text()
    assert "did not change the response" not in capsys.readouterr().err
