"""Loading and validating the configuration: TOML files with includes, --profile and --set overrides.

Each package owns the dataclasses of its own section; this module only reads the files, merges them,
applies overrides and turns the result into those dataclasses, checking every key on the way. Any
problem is one ConfigError naming the file (or `--set`), the dotted key and what was expected.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import hashlib
import math
import tomllib
import typing
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import tomli_w

from controller.config import ControllerConfig
from daq.config import DaqConfig
from hil.emulator_config import EmulatorConfig
from hil.plant_config import PlantConfig, integration_problem
from hil.profiles import PROFILE_KINDS
from hil.sensors import SensorConfig

REPO_CONFIGS = Path(__file__).resolve().parent.parent / "configs"
DEFAULT_CONFIG = Path("configs/mock.toml")
OVERRIDE_SOURCE = "--set"


class ConfigError(Exception):
    """A configuration problem: where it is (file and key) and what was expected."""

    def __init__(self, source: str, key: str, message: str):
        self.source = source
        self.key = key
        self.message = message
        where = f"{source}: {key}" if key else source
        super().__init__(f"{where}: {message}")


@dataclass(frozen=True)
class SessionConfig:
    """The `[session]` section: what runs and how fast."""

    backend: Literal["mock", "rig"] = "mock"
    sample_rate_hz: float = field(default=1000.0, metadata={"unit": "Hz", "ge": 50.0, "le": 20000.0})
    # 0 means the profile's own duration (including its fade-out)
    duration_s: float = field(default=0.0, metadata={"unit": "s", "ge": 0.0, "le": 86400.0})


@dataclass(frozen=True)
class LimitConfig:
    """A limit detector: `signal` outside [low, high] for `persistence_s` triggers `action`."""

    signal: Literal["a_body", "a_wheel", "defl_susp", "defl_tyre", "x_input"] = "defl_susp"
    low: float = -0.05
    high: float = 0.05
    persistence_s: float = field(default=0.05, metadata={"unit": "s", "ge": 0.0})
    action: Literal["indicate", "hold", "tapered_stop"] = "tapered_stop"

    def __post_init__(self) -> None:
        if not self.low < self.high:
            raise ValueError(f"high: must be above low ({self.low})")


@dataclass(frozen=True)
class RunConfig:
    """The `[run]` section: the real-time session (`rig run`)."""

    # the damping strategy of `rig run`: min | max | passive | fixed:U | adaptive | smooth | skyhook | groundhook
    damping: str = "adaptive"
    arm_s: float = field(default=1.0, metadata={"unit": "s", "gt": 0.0, "le": 30.0})
    # at rest while arming: at most this much noise (std) on the accelerations, this offset to tare
    rest_noise_max_m_s2: float = field(default=0.5, metadata={"unit": "m/s^2", "gt": 0.0})
    rest_offset_max: float = field(default=0.05, metadata={"gt": 0.0})
    taper_s: float = field(default=2.0, metadata={"unit": "s", "gt": 0.0, "le": 60.0})
    # no sensor frame for this long is a fault (mock hardware on a loaded 2-core VM stalls up to ~50 ms)
    stale_data_s: float = field(default=0.2, metadata={"unit": "s", "gt": 0.0})
    max_consecutive_overruns: int = field(default=50, metadata={"ge": 1})
    # a loop that skipped more than this fraction of its ticks over the last second is starved, even
    # when each overrun is followed by a tick on time (so the consecutive count never grows)
    max_missed_fraction: float = field(default=0.5, metadata={"gt": 0.0, "le": 1.0})
    # the real-time process counted no tick for this long: the supervisor ends it (the devices'
    # watchdogs take over). A loop that runs at all, however starved, is the missed share's. At least
    # 0.5 s: the loop publishes its count every 0.1 s and the supervisor looks every 0.1 s, so less
    # would act as about 0.2 s and say otherwise
    heartbeat_timeout_s: float = field(default=2.0, metadata={"unit": "s", "ge": 0.5, "le": 60.0})
    # what starts a tick: "timer", absolute deadlines every sample period; "frames", a frame's
    # arrival (the board is the clock), with the deadline one period on as the guard
    pacing: Literal["timer", "frames"] = "frames"
    # the CAN traffic log beside session.h5: every frame the loop sent and received, written by the
    # logger role with python-can's writers (can.blf / can.asc), timestamps on the session's clock
    can_log: Literal["blf", "asc", "none"] = "blf"
    # the sensor link over each half second: more lost or corrupt frames than this fraction is a
    # fault, and a board whose count advances more than 10 % off the session's rate is a fault
    max_frame_loss: float = field(default=0.1, metadata={"ge": 0.0, "le": 1.0})
    overrun_warning_interval_s: float = field(default=5.0, metadata={"unit": "s", "gt": 0.0})
    realtime_priority: int = field(default=0, metadata={"ge": 0, "le": 99})  # 0: normal scheduling
    cpu: int = field(default=-1, metadata={"ge": -1})  # -1: any CPU
    # the viewer past this resident memory is replaced by a fresh one writing the next rrd file
    # (the rerun SDK's memory grows through a long session); 0: never
    viewer_memory_cap_mib: float = field(default=1024.0, metadata={"unit": "MiB", "ge": 0.0})
    limits: list[LimitConfig] = field(default_factory=lambda: [
        LimitConfig("defl_susp", -0.055, 0.045, 0.05, "tapered_stop"),
        LimitConfig("a_body", -30.0, 30.0, 0.1, "indicate"),
    ])

    def __post_init__(self) -> None:
        from controller.baselines import fixed_damping

        if self.damping not in ("adaptive", "smooth", "skyhook", "groundhook"):
            try:
                fixed_damping(self.damping, 0.0)
            except ValueError as exc:
                raise ValueError(f"damping: {exc}") from None


@dataclass(frozen=True)
class Config:
    """The resolved configuration of one command."""

    session: SessionConfig
    plant: PlantConfig
    profile: Any  # one of hil.profiles.PROFILE_KINDS, chosen by its `kind`
    controller: ControllerConfig
    daq: DaqConfig = DaqConfig()
    emulator: EmulatorConfig = EmulatorConfig()
    sensors: SensorConfig = SensorConfig()
    run: RunConfig = RunConfig()
    source: str = ""

    def to_dict(self) -> dict:
        return {name: dataclasses.asdict(getattr(self, name)) for name in SECTIONS}

    def to_toml(self) -> str:
        return tomli_w.dumps(self.to_dict())


SECTIONS: dict[str, Any] = {
    "session": SessionConfig,
    "plant": PlantConfig,
    "profile": PROFILE_KINDS,
    "controller": ControllerConfig,
    "daq": DaqConfig,
    "emulator": EmulatorConfig,
    "sensors": SensorConfig,
    "run": RunConfig,
}


@functools.cache
def _type_hints(cls) -> dict:
    """A configuration dataclass's field types, resolved once (typing's resolution per field is a
    third of a configuration's load)."""
    return typing.get_type_hints(cls)


# --- reading files ------------------------------------------------------------------------------

def _read_toml(path: Path) -> dict:
    """The file's tables (a deep copy: callers merge into them). Parsed once per version of the file
    (its size and modification time): a campaign resolves thousands of configurations from the same
    few files."""
    try:
        st = path.stat()
    except FileNotFoundError:
        raise ConfigError(str(path), "", "file not found") from None
    except OSError as exc:
        raise ConfigError(str(path), "", f"cannot be read ({exc.strerror})") from None
    return copy.deepcopy(_parsed(path, st.st_mtime_ns, st.st_size))


@functools.lru_cache(maxsize=64)
def _parsed(path: Path, mtime_ns: int, size: int) -> dict:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(str(path), "", "file not found") from None
    except OSError as exc:
        raise ConfigError(str(path), "", f"cannot be read ({exc.strerror})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(str(path), "", f"is not valid TOML ({exc})") from None


def _display(path: Path) -> str:
    """A path as the user would type it: relative to the working directory where possible."""
    try:
        return str(path.relative_to(Path.cwd()))
    except ValueError:
        return str(path)


def _record_sources(data: dict, source: str, prefix: str, sources: dict[str, str]) -> None:
    for key, value in data.items():
        dotted = f"{prefix}{key}"
        sources[dotted] = source
        if isinstance(value, dict):
            _record_sources(value, source, dotted + ".", sources)


def _merge(base: dict, top: dict) -> dict:
    """Deep merge: tables merge key by key, anything else in `top` replaces what `base` had.
    A table of another `kind` (a different profile, say) replaces the one it overrides whole."""
    out = dict(base)
    for key, value in top.items():
        old = out.get(key)
        if isinstance(value, dict) and isinstance(old, dict) and value.get("kind", old.get("kind")) == old.get("kind"):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def _load_file(path: Path, sources: dict[str, str], chain: tuple[Path, ...] = ()) -> dict:
    path = path.resolve()
    if path in chain:
        raise ConfigError(str(path), "include", "includes itself (through " +
                          " -> ".join(p.name for p in chain) + ")")
    try:
        data = _read_toml(path)
    except ConfigError as exc:
        raise ConfigError(_display(path), exc.key, exc.message) from None
    includes = data.pop("include", [])
    if isinstance(includes, str):
        includes = [includes]
    if not isinstance(includes, list) or not all(isinstance(i, str) for i in includes):
        raise ConfigError(str(path), "include", "expected a list of file paths relative to this file")
    merged: dict = {}
    for name in includes:
        merged = _merge(merged, _load_file(path.parent / name, sources, chain + (path,)))
    _record_sources(data, _display(path), "", sources)
    return _merge(merged, data)


def _resolve_profile(profile: str, config_path: Path) -> Path:
    """A profile is a file path, or the name of a file in the profiles/ folder beside the config."""
    candidate = Path(profile)
    if candidate.suffix == ".toml" and candidate.exists():
        return candidate
    for folder in (config_path.parent / "profiles", REPO_CONFIGS / "profiles"):
        named = folder / f"{profile}.toml"
        if named.exists():
            return named
    known = sorted(p.stem for p in (config_path.parent / "profiles").glob("*.toml"))
    raise ConfigError("--profile", "", f"no profile named {profile!r}; expected a .toml file or one "
                                       f"of {known}")


def parse_override(text: str) -> tuple[str, Any]:
    """`section.key=value`, the value in TOML syntax (a bare word is taken as a string)."""
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key or "." not in key:
        raise ConfigError(OVERRIDE_SOURCE, text, "expected section.key=value, e.g. "
                                                 "plant.friction.coulomb_n=0")
    raw = raw.strip()
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        if not raw or any(c in raw for c in "[]{}\"'=,"):
            raise ConfigError(OVERRIDE_SOURCE, key, f"value {raw!r} is not valid TOML") from None
        value = raw
    return key, value


def _apply_override(data: dict, key: str, value: Any) -> None:
    parts = key.split(".")
    node = data
    for i, part in enumerate(parts[:-1]):
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            raise ConfigError(OVERRIDE_SOURCE, key, f"{'.'.join(parts[:i + 1])} is a value, not a table")
        node = child
    node[parts[-1]] = value


def load_config(path: str | Path | None = None, overrides: list[str] | tuple[str, ...] = (),
                profile: str | None = None, duration_s: float | None = None) -> Config:
    """Read, merge, override and validate; raises ConfigError on the first problem."""
    config_path = Path(path) if path is not None else DEFAULT_CONFIG
    if path is None and not config_path.exists():
        config_path = REPO_CONFIGS / "mock.toml"
    sources: dict[str, str] = {}
    data = _load_file(config_path, sources)
    if profile is not None:
        profile_sources: dict[str, str] = {}
        profile_data = _load_file(_resolve_profile(profile, config_path), profile_sources)
        if set(profile_data) != {"profile"}:
            raise ConfigError(str(_resolve_profile(profile, config_path)), "",
                              "a profile file holds only a [profile] table")
        data["profile"] = profile_data["profile"]
        for key in [k for k in sources if k == "profile" or k.startswith("profile.")]:
            del sources[key]
        sources.update(profile_sources)
    for text in overrides:
        key, value = parse_override(text)
        _apply_override(data, key, value)
        sources[key] = OVERRIDE_SOURCE
    if duration_s is not None:
        _apply_override(data, "session.duration_s", duration_s)
        sources["session.duration_s"] = "--duration"
    return build_config(data, sources, str(config_path))


def build_config(data: dict, sources: dict[str, str], source: str) -> Config:
    unknown = sorted(set(data) - set(SECTIONS))
    if unknown:
        key = unknown[0]
        raise ConfigError(_where(key, sources, source), key,
                          f"unknown section; expected one of {sorted(SECTIONS)}")
    built = {}
    for name, kind in SECTIONS.items():
        built[name] = _build(kind, data.get(name, {}), name, sources, source)
    emu_priority, rt_priority = built["emulator"].realtime_priority, built["run"].realtime_priority
    if rt_priority and emu_priority >= rt_priority:
        # the mock hardware must never pre-empt the real-time loop it serves
        key = "emulator.realtime_priority"
        raise ConfigError(_where(key, sources, source), key,
                          f"{emu_priority} must be below run.realtime_priority ({rt_priority})")
    problem = integration_problem(built["plant"], built["session"].sample_rate_hz)
    if problem is not None:  # refused here, not found as NaN signals after the session
        key = "plant.substeps"
        raise ConfigError(_where(key, sources, source), key, problem)
    sw = built["controller"].switching
    if sw.source == "config" and sw.calibrated_plant:
        this_plant = plant_fingerprint(built["plant"])
        if sw.calibrated_plant != this_plant:
            key = "controller.switching.calibrated_plant"
            warnings.warn(f"{_where(key, sources, source)}: the switching points were calibrated on another plant "
                          f"(fingerprint {sw.calibrated_plant}, this one {this_plant}): run rig calibrate on this one, "
                          f"or switch at its linearised points with --set controller.switching.source=\"computed\"",
                          CalibrationWarning, stacklevel=3)
    return Config(source=source, **built)


class CalibrationWarning(UserWarning):
    """Measured switching points used on a plant other than the one they were measured on."""


def plant_fingerprint(plant: PlantConfig) -> str:
    """A short hash of every plant parameter: what `rig calibrate` records its points were measured on."""
    return hashlib.sha256(repr(dataclasses.asdict(plant)).encode()).hexdigest()[:12]


# --- turning tables into dataclasses ------------------------------------------------------------

def _where(key: str, sources: dict[str, str], default: str) -> str:
    """The file (or --set) that gave this key, its nearest parent table, or what lies under it."""
    probe = key
    while probe:
        if probe in sources:
            return sources[probe]
        if probe.endswith("]"):  # an entry of a list of tables: the list's own source
            probe = probe.rpartition("[")[0]
            continue
        probe = probe.rpartition(".")[0]
    below = [src for k, src in sources.items() if k.startswith(key + ".")]
    return below[-1] if below else default


def _describe(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if tp is float:
        return "a number"
    if tp is int:
        return "an integer"
    if tp is bool:
        return "true or false"
    if tp is str:
        return "a string"
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(tp))
    if origin is list:
        return f"a list of {_describe(typing.get_args(tp)[0]).removeprefix('a ').removeprefix('an ')}s"
    if dataclasses.is_dataclass(tp):
        return "a table"
    return str(tp)


def _convert(tp: Any, value: Any, key: str, sources: dict[str, str], default_source: str) -> Any:
    where = _where(key, sources, default_source)

    def fail() -> typing.NoReturn:
        raise ConfigError(where, key, f"expected {_describe(tp)}, got {value!r}")

    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp) or isinstance(tp, dict):
        return _build(tp, value, key, sources, default_source)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            fail()
        if not math.isfinite(value):
            raise ConfigError(where, key, f"expected a finite number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            fail()
        return value
    if tp is bool:
        if not isinstance(value, bool):
            fail()
        return value
    if tp is str:
        if not isinstance(value, str):
            fail()
        return value
    if origin is Literal:
        if value not in typing.get_args(tp) or isinstance(value, bool):
            fail()
        return value
    if origin is list:
        if not isinstance(value, list):
            fail()
        (item_tp,) = typing.get_args(tp)
        return [_convert(item_tp, v, f"{key}[{i}]", sources, default_source) for i, v in enumerate(value)]
    raise TypeError(f"configuration type {tp!r} of {key} is not supported")


def _check_range(meta: typing.Mapping, value: Any, key: str, where: str) -> None:
    bounds = (("gt", lambda v, b: v > b, ">"), ("ge", lambda v, b: v >= b, ">="),
              ("lt", lambda v, b: v < b, "<"), ("le", lambda v, b: v <= b, "<="))
    for name, ok, _ in bounds:
        if name in meta and not ok(value, meta[name]):
            unit = f" {meta['unit']}" if "unit" in meta else ""
            wanted = " and ".join(f"{s} {meta[n]:g}{unit}" for n, _, s in bounds if n in meta)
            raise ConfigError(where, key, f"expected a value {wanted}, got {value!r}")


def _build(cls: Any, data: Any, prefix: str, sources: dict[str, str], default_source: str) -> Any:
    where = _where(prefix, sources, default_source)
    if not isinstance(data, dict):
        raise ConfigError(where, prefix, f"expected a table, got {data!r}")
    if isinstance(cls, dict):  # a tagged union: the `kind` key picks the class
        kind = data.get("kind")
        if not isinstance(kind, str) or kind not in cls:  # a list or a table is no kind either
            raise ConfigError(_where(f"{prefix}.kind", sources, default_source), f"{prefix}.kind",
                              f"expected one of {sorted(cls)}, got {kind!r}")
        cls = cls[kind]
    hints = _type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        key = f"{prefix}.{unknown[0]}"
        raise ConfigError(_where(key, sources, default_source), key,
                          f"unknown key; expected one of {sorted(fields)}")
    values = {}
    for name, value in data.items():
        key = f"{prefix}.{name}"
        converted = _convert(hints[name], value, key, sources, default_source)
        _check_range(fields[name].metadata, converted, key, _where(key, sources, default_source))
        values[name] = converted
    try:
        return cls(**values)
    except ValueError as exc:
        name, sep, message = str(exc).partition(": ")
        if sep and name in fields:
            key = f"{prefix}.{name}"
            raise ConfigError(_where(key, sources, default_source), key, message) from None
        raise ConfigError(where, prefix, str(exc)) from None

