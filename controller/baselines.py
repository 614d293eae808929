"""Damping strategies that need no identifier: fixed commands (min, max, passive, fixed:U)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class FixedDamping:
    """A constant command u in [0, 1] (0 = minimum, 1 = maximum damping)."""

    level: float
    mode: str  # "min", "max", "passive" or "fixed"

    def __post_init__(self) -> None:
        if not 0.0 <= self.level <= 1.0:
            raise ValueError(f"damping level must be within [0, 1], got {self.level}")


def fixed_damping(spec: str, passive_level: float) -> FixedDamping:
    """Parse `min`, `max`, `passive` or `fixed:U` into a FixedDamping."""
    if spec == "min":
        return FixedDamping(0.0, "min")
    if spec == "max":
        return FixedDamping(1.0, "max")
    if spec == "passive":
        return FixedDamping(passive_level, "passive")
    if spec.startswith("fixed:"):
        text = spec.removeprefix("fixed:")
        try:
            level = float(text)
        except ValueError:
            raise ValueError(f"--damping fixed:U needs a number U in [0, 1], got {text!r}") from None
        return FixedDamping(level, "fixed")
    raise ValueError(f"--damping must be min, max, passive, fixed:U, adaptive, smooth, skyhook or groundhook, "
                     f"got {spec!r}")
