"""Scenario configuration shared by the companion, the vehicle and the studies.

A scenario (ARCHITECTURE.md section 8) is a TOML file: plant, disturbance, reference,
initial condition and controller gains. ``paper_helix.toml`` is the fixed
paper scenario; every result that says "paper-helix" loads it.
"""

from geopid.scenario.config import (
    ACTUATIONS,
    REFERENCE_KINDS,
    AttitudeGains,
    ControlConfig,
    DisturbanceConfig,
    InitialConfig,
    NoiseConfig,
    PlantConfig,
    PositionGains,
    ReferenceConfig,
    Scenario,
    ScenarioError,
    apply_overrides,
    list_scenarios,
    load_scenario,
    scenario_from_dict,
    scenario_path,
)

__all__ = [
    "ACTUATIONS",
    "REFERENCE_KINDS",
    "AttitudeGains",
    "ControlConfig",
    "DisturbanceConfig",
    "InitialConfig",
    "NoiseConfig",
    "PlantConfig",
    "PositionGains",
    "ReferenceConfig",
    "Scenario",
    "ScenarioError",
    "apply_overrides",
    "list_scenarios",
    "load_scenario",
    "scenario_from_dict",
    "scenario_path",
]
