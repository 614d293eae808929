"""Turning `--damping`, `--criterion` and `--identifier` into the damping controller of a session."""

from __future__ import annotations

from controller.baselines import fixed_damping
from controller.damping_controller import DampingController
from controller.linear import LinearPlant
from controller.switching import SwitchingPoints, switching_points
from hil.plant_config import PlantConfig

from .config import Config

CLOSED_LOOP_MODES = ("adaptive", "smooth", "skyhook", "groundhook")
DAMPING_CHOICES = "min | max | passive | fixed:U | adaptive | smooth | skyhook | groundhook"


def linearised(plant: PlantConfig) -> LinearPlant:
    """Small-signal parameters of the configured plant (slopes of its tables at zero)."""
    return LinearPlant(M=plant.sprung_mass_kg, m=plant.unsprung_mass_kg, k_M=plant.linear_stiffness_n_m(),
                       k_m=plant.tyre.stiffness_n_m, c_m=plant.tyre.damping_ns_m,
                       c_min=plant.damper.linear_min_ns_m(), c_max=plant.damper.linear_max_ns_m())


def make_damping(config: Config, spec: str, criterion: str | None = None, identifier: str | None = None,
                 points: SwitchingPoints | None = None) -> DampingController:
    """A fixed command or a closed loop; criterion and identifier default to the configuration's."""
    fs = config.session.sample_rate_hz
    if spec not in CLOSED_LOOP_MODES:
        return DampingController.fixed(fixed_damping(spec, config.controller.passive_level), fs)
    criterion = criterion or config.controller.criterion
    identifier = identifier or config.controller.identifier
    lp = linearised(config.plant)
    if points is None:
        points = switching_points(config.controller, criterion, lp)
    return DampingController.closed_loop(config.controller, spec, criterion, identifier, fs, points, lp)
