"""Where the policy switches: the switching points of a criterion, computed from the linearised
plant, given in the configuration, or calibrated (and then possibly scheduled by input amplitude)."""

from __future__ import annotations

from dataclasses import dataclass

from .config import ControllerConfig
from .linear import crossovers_hz, switching_table


@dataclass(frozen=True)
class SwitchingPoints:
    points_hz: list[float]
    first: str  # "min" or "max": the setting below the first point
    source: str  # "computed", "config" or "calibrated"
    # by input amplitude: (amplitude m, points Hz, first setting); points_hz / first are then the
    # set of the middle amplitude, for display
    schedule: tuple[tuple[float, tuple[float, ...], str], ...] = ()

    def describe(self) -> str:
        if self.schedule:
            # short: a session's events hold 240 bytes, and 13 sets spelt out were cut mid-list
            # (`rig invariants --config FILE` lists every set)
            amps = [a * 1000 for a, _, _ in self.schedule]
            return (f"points by the input's amplitude ({self.source}: {len(amps)} calibrated sets, "
                    f"{min(amps):g}-{max(amps):g} mm, interpolated between neighbouring sets where "
                    f"their points pair up)")
        pts = ", ".join(f"{f:.3f}" for f in self.points_hz)
        return f"{self.source} points [{pts}] Hz ({self.first} below the first)"


def computed_points(linear_plant, criterion: str) -> SwitchingPoints:
    """The linearised plant's min/max crossovers and the setting below the first."""
    table = switching_table(linear_plant, criterion)
    return SwitchingPoints(crossovers_hz(linear_plant, criterion), table[0]["setting"], "computed")


def scheduled_points(schedule, source: str) -> SwitchingPoints:
    middle = schedule[len(schedule) // 2]
    return SwitchingPoints(list(middle[1]), middle[2], source, tuple(schedule))


def switching_points(controller: ControllerConfig, criterion: str, linear_plant) -> SwitchingPoints:
    """The points the policy switches at, for a criterion, from where the configuration says."""
    sw = controller.switching
    if sw.source == "config" and sw.amplitudes_m:
        sets = getattr(sw, f"{criterion}_by_amplitude_hz")
        firsts = getattr(sw, f"{criterion}_first_by_amplitude")
        schedule = tuple((a, tuple(pts), first) for a, pts, first in zip(sw.amplitudes_m, sets, firsts, strict=True))
        return scheduled_points(schedule, "config")
    if sw.source == "config":
        return SwitchingPoints(list(getattr(sw, f"{criterion}_hz")), getattr(sw, f"{criterion}_first"), "config")
    return computed_points(linear_plant, criterion)
