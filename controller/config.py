"""The `[controller]` section: how the damping is decided."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from .policy import MAX_SETS

IdentifierName = Literal["zero_crossing", "sogi_fll", "notch", "sine_fit", "fft"]
Criterion = Literal["safety", "comfort", "travel"]
Setting = Literal["min", "max"]


def _ascending_positive(name: str, values: list[float]) -> None:
    if any(v <= 0 for v in values) or any(b <= a for a, b in zip(values, values[1:], strict=False)):
        raise ValueError(f"{name}: must be positive and strictly increasing, got {values}")


@dataclass(frozen=True)
class SwitchingConfig:
    """Where the switching points come from. "computed": the linearised plant's min/max crossovers;
    "config": the lists below (what `rig calibrate` writes), each band's setting alternating from
    the `*_first` setting below the first point. With `amplitudes_m` (what `rig calibrate
    --amplitudes` writes) the points are scheduled by the input's amplitude: `*_by_amplitude_hz`
    holds one list of points per amplitude and `*_first_by_amplitude` its first setting, and the
    policy uses the set of the amplitude nearest the estimated one."""

    source: Literal["computed", "config"] = "computed"
    safety_hz: list[float] = field(default_factory=list, metadata={"unit": "Hz"})
    comfort_hz: list[float] = field(default_factory=list, metadata={"unit": "Hz"})
    travel_hz: list[float] = field(default_factory=list, metadata={"unit": "Hz"})
    safety_first: Setting = "max"
    comfort_first: Setting = "max"
    travel_first: Setting = "max"
    amplitudes_m: list[float] = field(default_factory=list, metadata={"unit": "m"})
    safety_by_amplitude_hz: list[list[float]] = field(default_factory=list, metadata={"unit": "Hz"})
    comfort_by_amplitude_hz: list[list[float]] = field(default_factory=list, metadata={"unit": "Hz"})
    travel_by_amplitude_hz: list[list[float]] = field(default_factory=list, metadata={"unit": "Hz"})
    safety_first_by_amplitude: list[Setting] = field(default_factory=list)
    comfort_first_by_amplitude: list[Setting] = field(default_factory=list)
    travel_first_by_amplitude: list[Setting] = field(default_factory=list)
    # what `rig calibrate` measured them on (rig.config.plant_fingerprint): another plant is warned of
    calibrated_plant: str = ""

    def __post_init__(self) -> None:
        for name in ("safety_hz", "comfort_hz", "travel_hz"):
            values = getattr(self, name)
            _ascending_positive(name, values)
            if len(values) > 8:
                raise ValueError(f"{name}: at most 8 switching points, got {len(values)}")
        if not self.amplitudes_m:
            for c in ("safety", "comfort", "travel"):
                if getattr(self, f"{c}_by_amplitude_hz") or getattr(self, f"{c}_first_by_amplitude"):
                    raise ValueError(f"{c}_by_amplitude_hz: needs amplitudes_m (the amplitudes they were measured at)")
            return
        _ascending_positive("amplitudes_m", self.amplitudes_m)
        if len(self.amplitudes_m) > MAX_SETS:
            raise ValueError(f"amplitudes_m: at most {MAX_SETS} amplitudes, got {len(self.amplitudes_m)}")
        n = len(self.amplitudes_m)
        for c in ("safety", "comfort", "travel"):
            sets = getattr(self, f"{c}_by_amplitude_hz")
            firsts = getattr(self, f"{c}_first_by_amplitude")
            if len(sets) != n or len(firsts) != n:
                raise ValueError(f"{c}_by_amplitude_hz: needs one list of points and {c}_first_by_amplitude one "
                                 f"setting per amplitude of amplitudes_m ({n}), got {len(sets)} and {len(firsts)}")
            for i, pts in enumerate(sets):
                _ascending_positive(f"{c}_by_amplitude_hz[{i}]", pts)
                if len(pts) > 8:
                    raise ValueError(f"{c}_by_amplitude_hz[{i}]: at most 8 switching points, got {len(pts)}")


@dataclass(frozen=True)
class ControllerConfig:
    # the fixed command u of the "passive" baseline (a conventional damper between min and max)
    passive_level: float = field(default=0.35, metadata={"ge": 0.0, "le": 1.0})
    identifier: IdentifierName = "zero_crossing"
    criterion: Criterion = "safety"
    min_frequency_hz: float = field(default=0.4, metadata={"unit": "Hz", "gt": 0.0, "le": 5.0})
    max_frequency_hz: float = field(default=25.0, metadata={"unit": "Hz", "gt": 1.0, "le": 60.0})
    # sliding RMS window of the amplitude estimate, and the gate below which damping falls back to min
    amplitude_window_s: float = field(default=0.5, metadata={"unit": "s", "gt": 0.0, "le": 10.0})
    amplitude_gate_m_s2: float = field(default=0.02, metadata={"unit": "m/s^2", "ge": 0.0})
    gate_hysteresis: float = field(default=0.25, metadata={"ge": 0.0, "le": 2.0})
    # band switching: +- fraction around each point, and the shortest time between two switches
    hysteresis: float = field(default=0.03, metadata={"ge": 0.0, "le": 0.5})
    dwell_s: float = field(default=0.2, metadata={"unit": "s", "ge": 0.0, "le": 10.0})
    # ... narrowed to this once the estimate is steady (no reading off its mean by 1 % for 2 periods)
    settled_hysteresis: float = field(default=0.005, metadata={"ge": 0.0, "le": 0.5})
    # smooth variant: u ramps across +- this fraction around each point
    smooth_width: float = field(default=0.15, metadata={"gt": 0.0, "lt": 1.0})
    switching: SwitchingConfig = field(default_factory=SwitchingConfig)

    def __post_init__(self) -> None:
        if self.max_frequency_hz <= self.min_frequency_hz:
            raise ValueError("max_frequency_hz: must be above min_frequency_hz")
