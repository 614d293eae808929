"""`rig campaign SPEC.toml --out DIR`: many lockstep sessions, on local processes or a Dask cluster.

A spec names a base configuration, a profile, the axes (any configuration key, with a list of
values, a linear range, or random samples drawn from the spec's seed), the strategies and
identifiers, and the metrics to keep. Each task is one lockstep session of the resolved
configuration, run in memory: a pure function of that configuration, so its result is cached under
DIR/tasks/ by a hash of the resolved configuration, the strategy, the identifier and the software
version. A campaign that is interrupted resumes: what is done is skipped. A task that raises is
recorded with its error and the campaign goes on. The result is DIR/results.parquet (one row per
task: its axes, strategy, identifier and every metric), DIR/summary.md and a plot per metric.

Executors are `concurrent.futures.Executor`s: local processes by default, or Dask distributed
(`pip install '.[dask]'`): a `LocalCluster`, or an existing scheduler (`distributed.Client(address)
.get_executor()`, with retries, so a lost worker's tasks run again elsewhere).
"""

from __future__ import annotations

import collections
import concurrent.futures as cf
import functools
import hashlib
import itertools
import json
import math
import shutil
import sys
import threading
import tomllib
import warnings
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from . import campaign_matrix
from .campaign_matrix import MatrixSettings
from .config import OVERRIDE_SOURCE, CalibrationWarning, ConfigError, load_config
from .lockstep import software_version

# what viewer.metrics.session_metrics gives of a session (ISO 2631-1 W_k: weighted_rms, MTVV, VDV)
METRICS = ("rms_dynamic_tyre_load_n", "weighted_rms_m_s2", "mtvv_m_s2", "vdv_m_s1_75", "rms_suspension_travel_m",
           "max_suspension_travel_m", "rms_a_body_m_s2", "switches", "mean_damping")
STRATEGIES = ("adaptive", "smooth", "min", "max", "passive", "skyhook", "groundhook")
# the metrics where less is better: each row gets <metric>_over_envelope, its value over the better of
# fixed min and max damping on the same configuration (when the spec runs both), the paper's measure
LOWER_IS_BETTER = ("rms_dynamic_tyre_load_n", "weighted_rms_m_s2", "mtvv_m_s2", "vdv_m_s1_75",
                   "rms_suspension_travel_m", "max_suspension_travel_m", "rms_a_body_m_s2")
ENVELOPE = "_over_envelope"
# a local worker process that dies (killed, out of memory) breaks its pool and every task still in it:
# those run again in a new pool, this many times, then are recorded as failed (Dask retries its own)
LOST_WORKER_RETRIES = 2


class SpecError(ValueError):
    """A spec that cannot run: names the file, the entry and what was expected."""

    def __init__(self, path: Path, where: str, message: str):
        super().__init__(f"{path}: {where}: {message}")


@dataclass(frozen=True)
class Axis:
    key: str
    values: tuple


@dataclass(frozen=True)
class Task:
    overrides: tuple[tuple[str, object], ...]  # (key, value) of each axis
    strategy: str
    identifier: str

    def override_texts(self) -> list[str]:
        return [f"{k}={json.dumps(v)}" for k, v in self.overrides]


@dataclass(frozen=True)
class Spec:
    path: Path
    name: str
    base: Path
    profile: str | None
    duration_s: float | None
    sets: tuple[str, ...]
    axes: tuple[Axis, ...]
    strategies: tuple[str, ...]
    identifiers: tuple[str, ...]
    metrics: tuple[str, ...]
    seed: int
    matrix: MatrixSettings | None = None  # [campaign.matrix]: the tasks are the matrix's cases
    tasks: tuple[Task, ...] = field(default=())
    keys: tuple[str, ...] = field(default=())  # each task's cache key (task_key), in the order of tasks


def _fixed_level(strategy) -> bool:
    """fixed:U with U a number in [0, 1]."""
    if not str(strategy).startswith("fixed:"):
        return False
    try:
        return 0.0 <= float(str(strategy)[6:]) <= 1.0
    except ValueError:
        return False


AXIS_ENTRIES = {"key", "values", "range", "random"}
FORM_ENTRIES = {"range": {"start", "stop", "num"}, "random": {"low", "high", "n"}}


def _axis(path: Path, i: int, entry: dict, rng: np.random.Generator) -> Axis:
    where = f"axis {i + 1}"
    key = entry.get("key")
    if not isinstance(key, str) or not key:
        raise SpecError(path, where, "needs key = \"section.name\" (a configuration key)")
    where = f"axis {key!r}"
    if "." not in key.strip(".") or not all(part.strip() for part in key.split(".")):
        raise SpecError(path, where, "key: a section and a name, e.g. \"plant.sprung_mass_kg\" (one key, not a "
                                     "whole section)")
    unknown = sorted(set(entry) - AXIS_ENTRIES)
    if unknown:
        raise SpecError(path, where, f"unknown entry {unknown[0]!r}; expected key and one of values, range, random")
    for form, names in FORM_ENTRIES.items():
        if isinstance(entry.get(form), dict) and set(entry[form]) - names:
            raise SpecError(path, where, f"{form}: unknown entry {sorted(set(entry[form]) - names)[0]!r}; "
                                         f"expected {', '.join(sorted(names))}")
    given = [k for k in ("values", "range", "random") if k in entry]
    if len(given) != 1:
        raise SpecError(path, where, "needs exactly one of values = [...], range = {start, stop, num}, "
                                     "random = {low, high, n}")
    if "values" in entry:
        values = entry["values"]
        if not isinstance(values, list) or not values:
            raise SpecError(path, where, "values: a non-empty list")
        if any(isinstance(v, list | dict) for v in values):  # (its rows, plots and cache keys take scalars)
            raise SpecError(path, where, "values: numbers, strings or booleans; a list-valued key (such as "
                                         "profile.frequencies_hz) cannot be an axis: set it in [campaign] set")
        if len({_same_value(v) for v in values}) != len(values):
            raise SpecError(path, where, "values: a value given twice (its tasks would be run twice)")
    elif "range" in entry:
        values = _generated(path, where, entry, "range", "{start = A, stop = B, num = N}", "num",
                            lambda r, n: np.linspace(float(r["start"]), float(r["stop"]), n))
    else:
        r = entry["random"]
        if isinstance(r, dict) and isinstance(r.get("low"), int | float) and isinstance(r.get("high"), int | float) \
                and not r["low"] < r["high"]:
            raise SpecError(path, where, f"random: low must be below high, got low = {r['low']}, high = {r['high']}")
        values = _generated(path, where, entry, "random", "{low = A, high = B, n = N}", "n",
                            lambda r, n: rng.uniform(float(r["low"]), float(r["high"]), n))
    return Axis(key, tuple(values))


def _same_value(v) -> str:
    """What makes two axis values the same task: 300 and 300.0 are one value (the configuration
    takes both as 300.0), true and 1 are not."""
    return json.dumps(float(v) if isinstance(v, int) and not isinstance(v, bool) else v)


def _whole(value) -> bool:
    """An integer, and not a boolean (TOML's true is Python's 1)."""
    return isinstance(value, int) and not isinstance(value, bool)


def _generated(path: Path, where: str, entry: dict, form: str, usage: str, count_key: str, make) -> list[float]:
    """The values of an axis given as a generated form (range, random): `make(table, count)`."""
    table = entry[form]
    if isinstance(table, dict) and count_key in table and not _whole(table[count_key]):
        raise SpecError(path, where, f"{form}: {count_key} must be a whole number, got {table[count_key]!r}")
    try:
        count = int(table[count_key])
        values = [float(v) for v in make(table, count)] if count >= 1 else []
    except (KeyError, TypeError, ValueError):
        raise SpecError(path, where, f"{form} = {usage}") from None
    if count < 1:
        raise SpecError(path, where, f"{form}: {count_key} must be at least 1, got {count}")
    return values


CAMPAIGN_ENTRIES = {"name", "base", "profile", "duration_s", "set", "axis", "strategies", "identifiers", "metrics",
                    "seed", "matrix"}
SPEC_ENTRY_OF_FLAG = {"--duration": "duration_s", "--profile": "profile"}  # spec entries load_config gets as flags


def _campaign_table(path: Path) -> dict:
    """The spec's [campaign] table, its entries known and its lists lists."""
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise SpecError(path, "file", "no such campaign spec") from None
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(path, "TOML", str(exc)) from None
    c = data.get("campaign")
    if not isinstance(c, dict):
        raise SpecError(path, "[campaign]", "the spec needs a [campaign] table")
    others = sorted(set(data) - {"campaign"})
    if others:  # a misspelt table ([campain]) or an entry above [campaign] would be dropped silently
        raise SpecError(path, others[0], "unknown top-level entry; a spec is one [campaign] table "
                                         "(with its [campaign.matrix] and [[campaign.axis]] tables)")
    unknown = sorted(set(c) - CAMPAIGN_ENTRIES)
    if unknown:
        raise SpecError(path, unknown[0], "unknown entry of [campaign]; expected some of "
                                          + ", ".join(sorted(CAMPAIGN_ENTRIES)))
    for entry in ("axis", "set", "strategies", "identifiers", "metrics"):
        if entry in c and not isinstance(c[entry], list):
            raise SpecError(path, entry, "must be a list" + (" of [[campaign.axis]] tables" if entry == "axis" else ""))
    for entry in ("set", "strategies", "identifiers", "metrics"):
        odd = [v for v in c.get(entry, []) if not isinstance(v, str)]
        if odd:
            raise SpecError(path, entry, "a list of strings" + (' "section.key=value"' if entry == "set" else "")
                            + f", got {odd[0]!r}")
    bad_set = [v for v in c.get("set", []) if "=" not in v]
    if bad_set:
        raise SpecError(path, "set", f'each entry is "section.key=value", got {bad_set[0]!r}')
    if "seed" in c and not (_whole(c["seed"]) and c["seed"] >= 0):
        raise SpecError(path, "seed", f"a whole number >= 0, got {c['seed']!r}")
    if "duration_s" in c and not (isinstance(c["duration_s"], int | float) and not isinstance(c["duration_s"], bool)
                                  and math.isfinite(c["duration_s"]) and c["duration_s"] > 0):
        raise SpecError(path, "duration_s", f"a number of seconds > 0, got {c['duration_s']!r}")
    for entry in ("name", "base", "profile"):
        if entry in c and not isinstance(c[entry], str):
            raise SpecError(path, entry, f"a string, got {c[entry]!r}")
    if any(not isinstance(a, dict) for a in c.get("axis", [])):
        raise SpecError(path, "axis", "each axis is a [[campaign.axis]] table")
    return c


def _matrix(path: Path, c: dict) -> MatrixSettings | None:
    if "matrix" not in c:
        return None

    def fail(where, message):
        raise SpecError(path, where, message)

    if not isinstance(c["matrix"], dict):
        fail("[campaign.matrix]", "must be a table")
    if c.get("strategies", ["adaptive"]) != ["adaptive"]:
        fail("strategies", "a matrix runs adaptive (each case against fixed min and max itself): leave strategies out")
    return campaign_matrix.parse(c["matrix"], fail)


def _choices(path: Path, c: dict, matrix: MatrixSettings | None) -> tuple[tuple, tuple, tuple]:
    """The spec's strategies, identifiers and metrics, each checked against what exists."""
    from controller.identifier import ESTIMATORS

    strategies = tuple(c.get("strategies", ["adaptive"]))
    for s in strategies:
        if s not in STRATEGIES and not _fixed_level(s):
            raise SpecError(path, "strategies", f"{s!r}: expected one of {', '.join(STRATEGIES)} or fixed:U "
                                                "(U in 0..1)")
    identifiers = tuple(c.get("identifiers", ["zero_crossing"]))
    for ident in identifiers:
        if ident not in ESTIMATORS:
            raise SpecError(path, "identifiers", f"{ident!r}: expected some of {', '.join(ESTIMATORS)}")
    known = campaign_matrix.METRICS if matrix else METRICS
    metrics = tuple(c.get("metrics", list(known)))
    for entry, values in (("strategies", strategies), ("identifiers", identifiers), ("metrics", metrics)):
        if len(set(values)) != len(values):
            raise SpecError(path, entry, "a value given twice" + ("" if entry == "metrics" else
                                                                 " (its tasks would be run twice)"))
    for m in metrics:
        if m not in known:
            raise SpecError(path, "metrics", f"{m!r}: expected some of {', '.join(known)}")
    if not strategies or not identifiers or not metrics:
        raise SpecError(path, "strategies / identifiers / metrics", "an empty list")
    return strategies, identifiers, metrics


def _resolved_combination(spec: Spec, overrides: tuple):
    """One combination of axis values, resolved (every one must load: unknown keys, values out of
    range), and whether its plant drifted from the one the base's points were calibrated on."""
    axis_keys = {a.key for a in spec.axes}
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", CalibrationWarning)
            config = resolve(spec, Task(overrides, "", ""), quiet=False)
    except ConfigError as exc:
        # the spec's axes and `set` reach the configuration as --set overrides, its duration_s and
        # profile as --duration and --profile: named here by the spec's own words, not the flags'
        if exc.source == OVERRIDE_SOURCE:
            # the key as the configuration names it: the override's (one that does not parse is named
            # whole), or the part of it it fails at (an unknown section); an axis's key is named whole
            key = exc.key.partition("=")[0].strip()
            axis = next((k for k in axis_keys if k == key or k.startswith(key + ".")), None)
            where, message = (f"axis {axis!r}" if axis else f"set {exc.key!r}"), exc.message
            if axis and message.startswith("expected a table"):
                message += f" ({axis!r} is a section: an axis is one of its keys, e.g. {axis + '.<name>'!r})"
        elif exc.source in SPEC_ENTRY_OF_FLAG:
            where, message = SPEC_ENTRY_OF_FLAG[exc.source], exc.message
        elif overrides and _base_loads(spec):  # a check across keys that these axis values fail on a
            # base that loads (a plant the integrator cannot step): named by them, the key by the check
            where = _axes_where(overrides)
            message = f"{exc.key}: {exc.message}"
        else:  # the base configuration's own files
            where, message = "base", str(exc)
        raise SpecError(spec.path, where, message) from None
    if spec.matrix is not None:
        stroke = config.plant.vibrator.stroke_m
        if max(spec.matrix.amplitudes_m) > stroke:
            raise SpecError(spec.path, "matrix.amplitudes_mm", f"{1000 * max(spec.matrix.amplitudes_m):g} mm is "
                                                               f"beyond the vibrator's stroke ({1000 * stroke:g} mm)")
    return config, any(issubclass(w.category, CalibrationWarning) for w in caught)


def _axes_where(overrides: tuple) -> str:
    """A combination of axis values as a spec error names it."""
    return "axes " + ", ".join(f"{k} = {v!r}" for k, v in overrides)


def _check_rates(spec: Spec, overrides: tuple, config) -> None:
    """Refuse what every task of the combination would fail at: an identifier a closed-loop strategy
    runs that cannot track the controller's range at the sample rate, or a rate the comfort metrics'
    ISO 2631 weighting cannot be designed at (every task computes them)."""
    from controller.identifier import rate_problem
    from viewer.iso2631 import F2

    from .strategies import CLOSED_LOOP_MODES

    where = _axes_where(overrides) if overrides else "base"
    fs = config.session.sample_rate_hz
    if fs < 2.5 * F2:
        raise SpecError(spec.path, where, f"session.sample_rate_hz = {fs:g}: the sessions' comfort metrics (ISO "
                                          f"2631 W_k) need at least {2.5 * F2:g} Hz")
    if any(s in CLOSED_LOOP_MODES for s in spec.strategies):
        for ident in spec.identifiers:
            problem = rate_problem(ident, fs, config.controller.max_frequency_hz)
            if problem:
                raise SpecError(spec.path, where, f"identifiers: {problem} (controller.max_frequency_hz)")


def _base_loads(spec: Spec) -> bool:
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", CalibrationWarning)
            load_config(spec.base, list(spec.sets), profile=spec.profile, duration_s=spec.duration_s)
    except ConfigError:
        return False
    return True


def _axis_rng(seed: int, entry: dict) -> np.random.Generator:
    """A random axis's own stream, from the spec's seed and the axis's key: one axis's draws do not
    move when another axis gets more or fewer (they did with one stream for all, and every cached
    result of the other axes was lost), and n + 1 draws begin with the n drawn before."""
    key = entry.get("key") if isinstance(entry, dict) else None
    return np.random.default_rng([seed, zlib.crc32(str(key).encode())])


def load_spec(path: str | Path) -> Spec:
    """Read and check the spec, and check every task's configuration: a bad spec is refused here,
    before anything runs."""
    path = Path(path)
    c = _campaign_table(path)
    base = (path.parent / c.get("base", "../mock.toml")).resolve()
    seed = int(c.get("seed", 0))
    axes = tuple(_axis(path, i, a, _axis_rng(seed, a)) for i, a in enumerate(c.get("axis", [])))
    twice = sorted({a.key for a in axes if sum(b.key == a.key for b in axes) > 1})
    if twice:
        raise SpecError(path, f"axis {twice[0]!r}", "two axes name this key (one axis, with all its values)")
    matrix = _matrix(path, c)
    strategies, identifiers, metrics = _choices(path, c, matrix)
    spec = Spec(path, str(c.get("name", path.stem)), base, c.get("profile"),
                float(c["duration_s"]) if "duration_s" in c else None, tuple(c.get("set", [])), axes,
                strategies, identifiers, metrics, int(c.get("seed", 0)), matrix)
    resolved: dict[tuple, object] = {}  # each set of axis values, resolved once
    tasks = []
    drifted = 0
    for combo in itertools.product(*(a.values for a in axes)):
        overrides = tuple(zip((a.key for a in axes), combo, strict=True))
        resolved[overrides], drift = _resolved_combination(spec, overrides)
        _check_rates(spec, overrides, resolved[overrides])
        drifted += drift
        cases = campaign_matrix.cases(matrix, resolved[overrides]) if matrix else [()]
        tasks += [Task(overrides + case, s, ident) for case in cases for s in strategies for ident in identifiers]
    if not tasks:
        raise SpecError(path, "[campaign.matrix]", "no pair of its frequencies crosses a switching point")
    if matrix is not None:  # as rig robustness notes it: beyond the calibrated amplitudes the nearest set serves
        from .robustness import beyond_calibration

        sw = next(iter(resolved.values())).controller.switching
        beyond = beyond_calibration(sw, matrix.amplitudes_m) if sw.source == "config" else None
        if beyond:
            warnings.warn(f"{path}: matrix.amplitudes_mm {beyond}", CalibrationWarning, stacklevel=2)
    if drifted:  # once for the campaign, not once per task: plant axes drift the plant on purpose
        warnings.warn(f"{path}: {drifted} of {len(resolved)} axis combinations switch at points calibrated on "
                      f"another plant (the base's calibration, kept while the plant axes drift it)",
                      CalibrationWarning, stacklevel=2)
    version = code_version()
    tomls = {k: cfg.to_toml() for k, cfg in resolved.items()}
    keys = tuple(task_key(tomls[_axes_only(t.overrides)], t, version, matrix) for t in tasks)
    return Spec(**{**spec.__dict__, "tasks": tuple(tasks), "keys": keys})


def _axes_only(overrides: tuple) -> tuple:
    return tuple((k, v) for k, v in overrides if not k.startswith(campaign_matrix.PREFIX))


def resolve(spec: Spec, task: Task, quiet: bool = True):
    """The task's configuration: the base, the spec's `set`, the task's axis values (a matrix case's
    own entries are not configuration keys). `quiet`: no calibration warning (the spec's loading
    gave one for the campaign)."""
    axes = Task(_axes_only(task.overrides), task.strategy, task.identifier)
    texts = tuple(spec.sets) + tuple(axes.override_texts())
    if not quiet:
        return load_config(spec.base, list(texts), profile=spec.profile, duration_s=spec.duration_s)
    return _resolved_quietly(spec.base, texts, spec.profile, spec.duration_s)


@functools.lru_cache(maxsize=64)
def _resolved_quietly(base: Path, overrides: tuple[str, ...], profile: str | None, duration_s: float | None):
    """A configuration resolved once per worker: the tasks of one axis combination (a strategy
    each, an identifier each) share it, and its resolution (read, merge, validate: 7 ms) was half of
    a 10 s session's task. Configurations are frozen: sharing one is safe."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CalibrationWarning)
        return load_config(base, list(overrides), profile=profile, duration_s=duration_s)


def task_key(config_toml: str, task: Task, version: str, matrix: MatrixSettings | None = None) -> str:
    """The cache key: what the result depends on (the resolved configuration, the strategy, the
    identifier, a matrix case and the matrix's settings, the code), and nothing else: a fixed
    setting runs no identifier, so its tasks of every identifier share one key, and run once."""
    from .strategies import CLOSED_LOOP_MODES

    identifier = task.identifier if task.strategy in CLOSED_LOOP_MODES or matrix is not None else ""
    parts = [config_toml, task.strategy, identifier, version]
    if matrix is not None:
        parts += [repr(matrix)] + [f"{k}={v!r}" for k, v in task.overrides if k.startswith(campaign_matrix.PREFIX)]
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()[:20]


@functools.cache
def code_version() -> str:
    """The package's version and a hash of every source file of the project's packages: an edit
    (an editable install keeps the version) must not be answered from results of the old code.
    Once per process: the spec check and the table both ask."""
    from controller.kernel_cache import tree_hash

    root = Path(__file__).resolve().parent.parent
    digest = tree_hash(root, ("controller", "hil", "daq", "rig", "viewer"), software_version())
    return f"{software_version()}+{digest[:12]}"


def session_metrics_of(config, strategy: str, identifier: str | None) -> dict:
    """One lockstep session of the configuration in memory, and every metric of it."""
    from viewer.metrics import session_metrics

    from . import robustness as rb
    from .strategies import make_damping

    signals = rb.simulate(config, make_damping(config, strategy, identifier=identifier))
    fs = config.session.sample_rate_hz
    sig = {name: signals[name] for name in ("time", "a_body", "defl_susp", "defl_tyre")}
    for name in ("a_body", "defl_susp", "defl_tyre"):
        bad = np.flatnonzero(~np.isfinite(sig[name]))
        if bad.size:  # a metric of it would be NaN, or a number from an integration gone wrong
            raise FloatingPointError(f"the session diverged: {name} is not finite from t = {bad[0] / fs:.3f} s")
    return session_metrics(sig, None, {"damping": signals["u"]}, None, fs, config.plant.tyre.stiffness_n_m)


def run_task(args: tuple) -> dict:
    """One task's metrics (a pure function of its configuration: a worker needs nothing else)."""
    spec, task = args
    try:
        config = resolve(spec, task)
        if spec.matrix is not None:
            m = campaign_matrix.run(config, task.overrides, task.identifier, spec.matrix)
            return {"metrics": {k: float(m[k]) for k in spec.metrics}, "error": ""}
        m = session_metrics_of(config, task.strategy, task.identifier)
        metrics = {k: float(m.get(k, math.nan)) for k in spec.metrics}
        missing = [k for k, v in metrics.items() if math.isnan(v)]
        if missing:  # a row of NaNs is no result: recorded as failed, and tried again by a rerun
            return {"metrics": metrics, "error": f"no value for {', '.join(missing)}"}
        return {"metrics": metrics, "error": ""}
    except Exception as exc:  # noqa: BLE001 - recorded with the task, the campaign goes on
        return _failed(spec, f"{type(exc).__name__}: {exc}")


def _failed(spec: Spec, error: str) -> dict:
    return {"metrics": {m: math.nan for m in spec.metrics}, "error": error}


def _run_pending(spec: Spec, pending: dict, executor: str, jobs: int, scheduler: str | None, cache: Path,
                 results: dict, tick: Callable[[], None], grouped: bool = True) -> tuple[dict, set]:
    """Run the pending tasks ({key: task}) on a new executor, each result into `results` and the
    cache as it comes. Returns ({key: exception} of the tasks whose local worker process died, the
    keys that were running then): the pool is broken then, and every task still in it is lost, not
    only the ones that were running. A process pool hands out its submissions in order, at most one
    a worker and one more queued, so the running ones are the first jobs + 1 submissions not done when
    it broke. `grouped`: in submissions of an axis combination's tasks (see `_groups`), else one by
    one (a retry: a task that kills its worker then loses no other with it)."""
    lost = {}
    done: set[tuple] = set()
    running: set[str] = set()
    ex, close = make_executor(executor, jobs, scheduler)
    try:
        submissions = _groups(spec, pending) if grouped else [(k,) for k in pending]
        futures = {fut: keys for keys, fut in zip(submissions, submit(ex, spec, pending, submissions), strict=True)}
        for fut in cf.as_completed(futures):
            keys = futures[fut]
            try:
                group = fut.result()
            except cf.process.BrokenProcessPool as exc:
                if not lost:  # the first sign of the break: what was running then
                    unfinished = [sub for sub in submissions if sub not in done]
                    running = {k for sub in unfinished[:jobs + 1] for k in sub}
                lost.update((k, exc) for k in keys)
                continue
            except Exception as exc:  # noqa: BLE001 - e.g. Dask's worker lost after its retries: recorded
                group = [_failed(spec, f"{type(exc).__name__}: {exc}")] * len(keys)
            done.add(keys)
            for key, result in zip(keys, group, strict=True):
                if not result["error"]:  # errors are not cached: a rerun tries them again
                    tmp = cache / f"{key}.json.tmp"
                    tmp.write_text(json.dumps(result))
                    tmp.replace(cache / f"{key}.json")
                results[key] = result
                tick()
    finally:
        close()
    return lost, running


def _with_retries(pending: dict, run_round: Callable[[dict, bool], tuple[dict, set]]) -> dict[str, str]:
    """Run rounds (`run_round(pending, grouped)` -> lost, running: see `_run_pending`) until no task
    is pending; returns {key: why} of the tasks given up. Counted per task: how often it was running
    when its pool broke. A task running at LOST_WORKER_RETRIES breaks runs next alone, and is given
    up if its pool breaks then too: it takes its worker down. The tasks that were merely in a broken
    pool run again however often that happens (a worker killed three times by the OOM killer failed
    every task still queued while the retries were counted per pool), the least suspected first."""
    suspected: dict[str, int] = {}
    given_up: dict[str, str] = {}
    grouped = True
    while pending:
        light = sorted((k for k in pending if suspected.get(k, 0) < LOST_WORKER_RETRIES),
                       key=lambda k: suspected.get(k, 0))
        batch = {k: pending[k] for k in (light or [next(iter(pending))])}  # else a suspect alone
        lost, running = run_round(batch, grouped)
        grouped = False  # retries one by one: a task that kills its worker loses no other with it
        for key in running:
            suspected[key] = suspected.get(key, 0) + 1
        for key in lost:
            if suspected.get(key, 0) > LOST_WORKER_RETRIES:
                given_up[key] = (f"its worker died each of the {suspected[key]} times it ran, the last time "
                                 f"alone: {type(lost[key]).__name__}: {lost[key]}")
        pending = {k: v for k, v in pending.items() if (k not in batch or k in lost) and k not in given_up}
        if lost:
            n_up = sum(1 for k in lost if k in given_up)
            _say(f"{len(lost)} tasks lost their worker process ({next(iter(lost.values()))}): "
                 + (f"{n_up} recorded as failed (their worker died each time they ran), " if n_up else "")
                 + (f"running {len(pending)} again in new workers" if pending else "none left"))
    return given_up


def _say(message: str) -> None:
    """A note on the campaign's progress for its user (stderr), not a Python warning with its source line."""
    print(f"rig campaign: {message}", file=sys.stderr, flush=True)


GROUP_MAX = 8  # tasks of one axis combination sent together, at most


def _groups(spec: Spec, pending: dict) -> list[tuple[str, ...]]:
    """The pending tasks' keys in submissions: the tasks of one axis combination (its strategies and
    identifiers) together, up to GROUP_MAX, so that one worker resolves the combination's
    configuration once (sent one by one, two workers each resolved most of them: 7 ms of a 10 s
    session's 11 ms task). A matrix's cases go one by one: each is seconds of work, and resolving is
    nothing beside it."""
    if spec.matrix is not None:
        return [(k,) for k in pending]
    by_axes: dict[tuple, list[str]] = {}
    for key, task in pending.items():
        by_axes.setdefault(_axes_only(task.overrides), []).append(key)
    return [tuple(keys[i:i + GROUP_MAX]) for keys in by_axes.values() for i in range(0, len(keys), GROUP_MAX)]


def submit(ex: cf.Executor, spec: Spec, pending: dict, submissions: list[tuple[str, ...]]) -> list[cf.Future]:
    """Each submission's tasks (keys into `pending`) to the executor, a future each. Each goes with
    the spec less its axes' values, tasks and keys, which no task reads (its own values are in its
    overrides): with them every submission pickled the whole campaign (12 kB a task at 200 tasks,
    600 kB at 10 000: the main process's pickling grew with the square of the campaign)."""
    shared = replace(spec, axes=(), tasks=(), keys=())
    return [ex.submit(run_tasks, shared, [pending[k] for k in keys]) for keys in submissions]


def run_tasks(spec: Spec, tasks: list[Task]) -> list[dict]:
    """Tasks one after the other in this worker (`run_task` each)."""
    return [run_task((spec, t)) for t in tasks]


def make_executor(kind: str, jobs: int, scheduler: str | None = None):
    """(executor, close) for "local" (processes forked warm: `campaign_pool`) or "dask" (a
    LocalCluster, or `scheduler`)."""
    if kind == "local":
        from .campaign_pool import local_executor

        ex = local_executor(jobs)
        return ex, lambda: ex.shutdown(wait=True, cancel_futures=True)
    if kind == "dask":
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise RuntimeError("--executor dask needs Dask distributed: pip install '.[dask]'") from None
        scratch = None
        if scheduler:
            client = Client(scheduler)
            cluster = None
        else:
            # the workers' scratch space in a directory of this campaign's, removed with the cluster
            # (Dask's default, $TMPDIR/dask-scratch-space, outlives every run)
            import dask

            from .fork_server import remove_stale_scratch, scratch_dir

            remove_stale_scratch()
            scratch = scratch_dir("dask")
            with dask.config.set({"temporary-directory": scratch}):  # the scheduler's (made here)
                cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True, host="127.0.0.1",
                                       dashboard_address=None, local_directory=scratch,
                                       preload=["rig.campaign_dask_preload"])  # Ctrl-C is the campaign's
            client = Client(cluster)

        def close():
            client.close()
            if cluster is not None:
                cluster.close()
            if scratch is not None:
                shutil.rmtree(scratch, ignore_errors=True)
        return client.get_executor(retries=2, pure=False), close
    raise ValueError(f"unknown executor {kind!r}; expected local or dask")


@dataclass
class CampaignResult:
    rows: list[dict]
    ran: int
    cached: int
    failed: int


def run_campaign(spec: Spec, out: Path, executor: str = "local", jobs: int = 2, scheduler: str | None = None,
                 progress: Callable[[int, int], None] | None = None) -> CampaignResult:
    out.mkdir(parents=True, exist_ok=True)
    cache = out / "tasks"
    cache.mkdir(exist_ok=True)
    keys = spec.keys
    results: dict[str, dict] = {}
    unreadable = []
    for key in keys:
        path = cache / f"{key}.json"
        if path.exists():
            try:
                cached_result = json.loads(path.read_text())
                complete = all(m in cached_result["metrics"] for m in spec.metrics)  # else: a metric added since
            except (ValueError, KeyError, TypeError):  # (written whole and renamed: a damaged copy, say)
                unreadable.append(path.name)
                continue
            if complete:
                results[key] = cached_result
    if unreadable:
        _say(f"{len(unreadable)} cached results in {cache} could not be read (the first: {unreadable[0]}): "
             "those tasks run again")
    todo = [(k, t) for k, t in zip(keys, spec.tasks, strict=True) if k not in results]
    cached = len(spec.tasks) - len(todo)
    rows_of = collections.Counter(keys)  # the rows each key's result fills
    if progress is not None:
        progress(cached, len(spec.tasks))
    if todo:
        # the parent waits while the workers run: it imports what writing the results needs meanwhile
        # (matplotlib and pyarrow, 0.5 s, else after the last task)
        writers = threading.Thread(target=_import_writers, name="import-writers", daemon=True)
        writers.start()
        total = len(spec.tasks)

        def tick() -> None:
            if progress is not None:  # in tasks (rows): a fixed setting's result serves each identifier's row
                progress(sum(rows_of[k] for k in results), total)

        given_up = _with_retries(dict(todo), lambda pending, grouped: _run_pending(
            spec, pending, executor, jobs, scheduler, cache, results, tick, grouped=grouped))
        for key, why in given_up.items():
            results[key] = _failed(spec, why)
        tick()
    rows = []
    for key, t in zip(keys, spec.tasks, strict=True):
        r = results[key]
        rows.append({**{k: v for k, v in t.overrides}, "strategy": t.strategy, "identifier": t.identifier,
                     **{m: r["metrics"][m] for m in spec.metrics}, "error": r["error"], "task": key})
    add_envelope_ratios(rows, spec)
    write_table(out / "results.parquet", rows, spec)
    write_summary(out, rows, spec)
    return CampaignResult(rows, len(todo), cached, sum(1 for r in rows if r["error"]))


def _import_writers() -> None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot  # noqa: F401
        import pyarrow.parquet  # noqa: F401
    except Exception:  # noqa: BLE001 - the writers import them again and say what is wrong
        pass


def envelope_metrics(spec: Spec) -> list[str]:
    if not {"min", "max"} <= set(spec.strategies):
        return []
    return [m for m in spec.metrics if m in LOWER_IS_BETTER]


def add_envelope_ratios(rows: list[dict], spec: Spec) -> None:
    """<metric>_over_envelope on every row: its value over min(fixed min's, fixed max's) for the same
    axis values and identifier; NaN where either of those failed."""
    metrics = envelope_metrics(spec)
    if not metrics:
        return
    fixed = _fixed_settings(rows, spec)
    for r in rows:
        lo, hi = fixed.get(_combination(r, spec), (None, None))
        for m in metrics:
            bound = min(lo[m], hi[m]) if lo and hi and not lo["error"] and not hi["error"] else math.nan
            if bound == 0.0:  # a fixed setting's zero (no travel, no load): matched only by a zero
                r[m + ENVELOPE] = 1.0 if r[m] == 0.0 else math.inf
            else:
                r[m + ENVELOPE] = r[m] / bound if bound > 0 else math.nan


def _combination(row: dict, spec: Spec) -> tuple:
    """A row's axis values and identifier: what the strategies of one configuration share."""
    return (*(row[a.key] for a in spec.axes), row["identifier"])


def _fixed_settings(rows: list[dict], spec: Spec) -> dict[tuple, tuple[dict | None, dict | None]]:
    """Per combination (see _combination): its fixed-min row and its fixed-max row (None if not run)."""
    fixed: dict[tuple, tuple[dict | None, dict | None]] = {}
    for r in rows:
        if r["strategy"] in ("min", "max"):
            lo, hi = fixed.get(_combination(r, spec), (None, None))
            fixed[_combination(r, spec)] = (r, hi) if r["strategy"] == "min" else (lo, r)
    return fixed


def write_table(path: Path, rows: list[dict], spec: Spec) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.Table.from_pylist(rows)
    meta = {"rig.campaign": json.dumps({"spec": str(spec.path), "name": spec.name, "seed": spec.seed,
                                        "axes": [a.key for a in spec.axes], "software_version": code_version()})}
    pq.write_table(table.replace_schema_metadata(meta), path)


def _envelope_summary(rows: list[dict], spec: Spec) -> list[str]:
    """Per strategy and metric: its value over the better fixed setting, mean and worst, and per value
    of each axis the worst (where the strategy stops paying)."""
    metrics = envelope_metrics(spec)
    if not metrics:
        return []
    lines = ["## Over the lower envelope of fixed min and max", "",
             "Each configuration's value over the better of fixed min and max damping on it (1 = the envelope; "
             "below 1 beats both).", "", "| strategy | metric | mean | worst | worst at |", "|---|---|---:|---:|---|"]
    for s in spec.strategies:
        if s in ("min", "max"):
            continue
        for m in metrics:
            ok = [r for r in rows if r["strategy"] == s and not math.isnan(r.get(m + ENVELOPE, math.nan))]
            if ok:
                v = np.array([r[m + ENVELOPE] for r in ok])
                worst = ok[int(np.argmax(v))]
                at = ", ".join(f"{a.key} = {_text(worst[a.key])}" for a in spec.axes) or "-"
                lines.append(f"| {s} | {m} | {v.mean():.3f} | {v.max():.3f} | {at} |")
    lines.append("")
    for a in spec.axes:
        lines += [f"Worst over the envelope by `{a.key}` (adaptive):", "",
                  "| " + a.key + " | " + " | ".join(metrics) + " |", "|---|" + "---:|" * len(metrics)]
        for value in a.values:
            cells = []
            for m in metrics:
                v = [r[m + ENVELOPE] for r in rows if r["strategy"] == "adaptive" and r[a.key] == value
                     and not math.isnan(r.get(m + ENVELOPE, math.nan))]  # inf: worse than a fixed 0
                cells.append(f"{max(v):.3f}" if v else "-")
            lines.append(f"| {_text(value)} | " + " | ".join(cells) + " |")
        lines.append("")
    return lines


def _text(value) -> str:
    """An axis value for a table: numbers in at most six significant digits (random axes draw 17)."""
    return f"{value:.6g}" if isinstance(value, float) else str(value)


def _numeric(axis: Axis) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in axis.values)


def _line_groups(rows: list[dict], spec: Spec) -> dict[str, list[dict]]:
    """Rows by strategy and by the value of every axis that is not a number (a line each)."""
    labelled = [a.key for a in spec.axes if not _numeric(a)]
    groups: dict[str, list[dict]] = {}
    for r in rows:
        if not r["error"]:
            name = " ".join([r["strategy"]] + [f"{k.rsplit('.', 1)[-1]}={_text(r[k])}" for k in labelled])
            groups.setdefault(name, []).append(r)
    return groups


MAX_PANELS = 12  # beyond that many combinations of the non-numeric axes, one panel with a line each
POSITIVE_SPAN = 20.0  # values spanning more than this ratio are plotted on a log scale


def _plot_against(path: Path, rows: list[dict], spec: Spec, axis: str, metric: str) -> bool:
    """The metric against a numeric axis, averaged over the other numeric axes: a panel per value of
    the axes that are not numbers (a road class each), a line per strategy in one colour throughout,
    one legend beside them; a log scale where the values span more than POSITIVE_SPAN. False (and no
    file) when no task gave a result."""
    import matplotlib.pyplot as plt

    labelled = [a.key for a in spec.axes if not _numeric(a)]
    ok = [r for r in rows if not r["error"]]
    if not ok:
        return False
    by_combo: dict[tuple, list[dict]] = {}
    for r in ok:
        by_combo.setdefault(tuple(_text(r[k]) for k in labelled), []).append(r)
    if len(by_combo) > MAX_PANELS:  # too many to show apart: every group a line in one panel
        panels = {"": _line_groups(ok, spec)}
    else:
        panels = {}
        for combo, inside in sorted(by_combo.items()):
            title = ", ".join(f"{k.rsplit('.', 1)[-1]} = {v}" for k, v in zip(labelled, combo, strict=True))
            panels[title] = {s: [r for r in inside if r["strategy"] == s] for s in spec.strategies}
    names = list(dict.fromkeys(n for lines in panels.values() for n in lines))
    colours = {n: plt.get_cmap("tab10" if len(names) <= 10 else "tab20")(i % 20) for i, n in enumerate(names)}
    ncols = min(4, len(panels))
    nrows = math.ceil(len(panels) / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(3.4 * ncols + 1.8, 2.8 * nrows + 0.4), squeeze=False,
                             sharex=True, sharey=True, constrained_layout=True)
    values = []
    for ax, (title, lines) in zip(axes.flat, panels.items(), strict=False):
        for name, group in lines.items():
            xs = sorted({float(r[axis]) for r in group})
            ys = [np.nanmean([r[metric] for r in group if float(r[axis]) == x]) for x in xs]
            if xs:
                ax.plot(xs, ys, marker="o", color=colours[name], label=name)
                values += [y for y in ys if math.isfinite(y)]
        ax.set_title(title, fontsize=9)
        ax.grid(True, alpha=0.3)
    for ax in axes.flat[len(panels):]:
        ax.set_visible(False)
    positive = [v for v in values if v > 0]
    if positive and len(positive) == len(values) and max(positive) > POSITIVE_SPAN * min(positive):
        axes.flat[0].set_yscale("log")
    fig.supxlabel(axis, fontsize=9)
    fig.supylabel(metric, fontsize=9)
    if len(spec.axes) - len(labelled) > 1:
        fig.suptitle("mean over the other numeric axes", fontsize=9)
    handles = {n: h for ax in axes.flat for h, n in zip(*ax.get_legend_handles_labels(), strict=True)}
    if handles:
        fig.legend(list(handles.values()), list(handles), loc="outside right upper", fontsize=7)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return True


def _heat_map(path: Path, rows: list[dict], x: Axis, y: Axis, value: str, title: str) -> None:
    """Adaptive's `value` over two numeric axes, the worst over the others."""
    import matplotlib.pyplot as plt

    # in the axes' order of value (a random axis lists its values as drawn)
    xs, ys = sorted(x.values), sorted(y.values)
    grid = np.full((len(ys), len(xs)), np.nan)
    for i, yv in enumerate(ys):
        for j, xv in enumerate(xs):
            v = [r[value] for r in rows if r["strategy"] == "adaptive" and r[x.key] == xv and r[y.key] == yv
                 and math.isfinite(r.get(value, math.nan))]
            grid[i, j] = max(v) if v else np.nan
    from matplotlib.colors import TwoSlopeNorm

    fig, ax = plt.subplots(figsize=(7, 4.5), constrained_layout=True)
    # green below 1 (better than both fixed settings), red above, whatever the data's range
    finite = grid[np.isfinite(grid)]
    lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.9, 1.1)
    norm = TwoSlopeNorm(vcenter=1.0, vmin=min(lo, 0.999), vmax=max(hi, 1.001))
    im = ax.imshow(grid, origin="lower", aspect="auto", cmap="RdYlGn_r", norm=norm)
    # labels that fit: every one on a short axis, about a dozen on a long one, the x labels slanted
    step_x, step_y = max(1, len(xs) // 12), max(1, len(ys) // 12)
    ax.set_xticks(range(0, len(xs), step_x), [f"{v:.4g}" for v in xs[::step_x]], rotation=45, ha="right")
    ax.set_yticks(range(0, len(ys), step_y), [f"{v:.4g}" for v in ys[::step_y]])
    if grid.size <= 100:  # a number in each cell while they are large enough to hold one
        for i in range(grid.shape[0]):
            for j in range(grid.shape[1]):
                if np.isfinite(grid[i, j]):
                    ax.text(j, i, f"{grid[i, j]:.3f}", ha="center", va="center", fontsize=8)
    ax.set_xlabel(x.key)
    ax.set_ylabel(y.key)
    ax.set_title(title, fontsize=9)
    fig.colorbar(im, ax=ax)
    fig.savefig(path, dpi=90)
    plt.close(fig)


def write_summary(out: Path, rows: list[dict], spec: Spec) -> None:
    import matplotlib

    matplotlib.use("Agg")

    lines = [f"# Campaign {spec.name}", "", f"Spec `{spec.path}`, {len(rows)} tasks "
             f"({sum(1 for r in rows if r['error'])} failed), seed {spec.seed}.", ""]
    numeric = [a for a in spec.axes if _numeric(a)]
    for metric in spec.metrics:
        lines += [f"## {metric}", "", "| strategy | mean | min | max |", "|---|---:|---:|---:|"]
        for name, group in _line_groups(rows, spec).items():
            v = np.array([r[metric] for r in group], dtype=float)
            v = v[np.isfinite(v)]
            if v.size:
                lines.append(f"| {name} | {v.mean():.4g} | {v.min():.4g} | {v.max():.4g} |")
        lines.append("")
        if numeric and _plot_against(out / f"{metric}.png", rows, spec, numeric[0].key, metric):
            lines += [f"![{metric}]({metric}.png)", ""]
    if len(numeric) >= 2 and "adaptive" in spec.strategies:
        for metric in envelope_metrics(spec):
            name = f"heatmap-{metric}{ENVELOPE}.png"
            _heat_map(out / name, rows, numeric[0], numeric[1], metric + ENVELOPE,
                      f"adaptive {metric} over the envelope of min and max (worst over the other axes)")
            lines += [f"![{metric} over the envelope]({name})", ""]
    lines += _envelope_summary(rows, spec)
    lines += _no_difference(rows, spec)
    if spec.matrix is not None:
        lines += campaign_matrix.summary(rows)
    errors = [r for r in rows if r["error"]]
    if errors:
        lines += ["## Failed tasks", ""] + [f"- {r['task']}: {r['error']}" for r in errors] + [""]
    (out / "summary.md").write_text("\n".join(lines))
    _remove_stale_plots(out, {line[line.index("](") + 2:-1] for line in lines if line.startswith("![")})


def _same_response(rows: list[dict], spec: Spec) -> list[tuple]:
    """The combinations (see _combination) where fixed minimum and fixed maximum damping (both run,
    neither failed) gave the same value of every envelope metric: there the damper's whole range
    changed nothing. (Strategies that merely agree say nothing of the kind: an adaptive run that never
    left minimum equals fixed minimum.)"""
    metrics = envelope_metrics(spec)
    return [combination for combination, (lo, hi) in _fixed_settings(rows, spec).items()
            if metrics and lo and hi and not lo["error"] and not hi["error"]
            and all(math.isclose(lo[m], hi[m], rel_tol=1e-9, abs_tol=0.0) for m in metrics)]


def _no_difference(rows: list[dict], spec: Spec) -> list[str]:
    """A section (and a note on stderr) for the combinations where the damper's setting made no difference."""
    same = _same_response(rows, spec)
    if not same:
        return []
    total = len({_combination(r, spec) for r in rows})
    first = ", ".join(f"{a.key} = {v!r}" for a, v in zip(spec.axes, same[0], strict=False)) or "the base configuration"
    text = (f"On {len(same)} of {total} axis combinations fixed minimum and fixed maximum damping gave the same "
            f"{', '.join(envelope_metrics(spec))}: the damper's setting did not change "
            f"the response (a suspension that friction holds stuck for the whole session does this: a longer "
            f"duration_s, a larger input or less plant.friction lets it move). The first: {first}.")
    _say(text)
    return ["## Where the damper's setting made no difference", "", text, ""]


def _remove_stale_plots(out: Path, drawn: set[str]) -> None:
    """The plots an earlier run into the same directory drew that this summary does not show (a
    metric or an axis left out of the spec since): only the names this module gives its plots."""
    ours = {f"{m}.png" for m in (*METRICS, *campaign_matrix.METRICS)}
    ours |= {f"heatmap-{m}{ENVELOPE}.png" for m in LOWER_IS_BETTER}
    for name in ours - drawn:
        (out / name).unlink(missing_ok=True)
