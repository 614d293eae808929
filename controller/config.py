"""The `[controller]` section: how the damping is decided."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class ControllerConfig:
    # the fixed command u of the "passive" baseline (a conventional damper between min and max)
    passive_level: float = field(default=0.35, metadata={"ge": 0.0, "le": 1.0})
