"""Scenario loader: bundled files, overrides, validation of every key, the paper's gain conditions."""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import pytest

from geopid.scenario import (
    ScenarioError,
    apply_overrides,
    list_scenarios,
    load_scenario,
)
from geopid.scenario.config import SCHEMA, parse_override


def test_bundled_scenarios_all_load() -> None:
    names = list_scenarios()
    assert {"paper-helix", "hover", "figure-eight", "step", "spin"} <= set(names)
    for n in names:
        sc = load_scenario(n)
        assert sc.duration > 0 and sc.n_steps >= 1
        # the same name with underscores resolves to the same file
        assert load_scenario(n.replace("-", "_")).source == sc.source


def test_paper_helix_is_design_section_8() -> None:
    sc = load_scenario("paper-helix")
    assert sc.name == "paper-helix"
    assert sc.plant.physics_dt == 0.01 and sc.plant.integrator == "paper" and sc.plant.actuation == "wrench"
    g = sc.control.attitude_gains
    assert g.K == (0.9, 1.0, 1.1) and (g.k_P, g.k_D, g.k_I) == (8.0, 2.5, 0.5)
    assert g.k_DI == pytest.approx(2.0)
    assert sc.control.position_gains.P == (17.0,) * 3 and sc.control.position_gains.L_v == (14.0,) * 3
    assert sc.reference.kind == "helix" and sc.reference.radius == 1.0 and sc.reference.period == 10.0
    assert sc.reference.climb_rate == 0.2
    d = sc.disturbance
    assert d.kind == "sinusoid" and d.constant == (0.10, -0.06, 0.04) and d.amplitude == (0.05, 0.05, 0.02)
    assert d.omega == pytest.approx(math.pi) and d.phase[1] == pytest.approx(math.pi / 2)
    assert sc.initial.offset == (-1.0, 0.0, 0.0)
    assert sc.duration == 30.0 and sc.metrics_window == 10.0
    assert sc.control_steps == 1 and sc.n_steps == 3000


def test_variants_differ_from_paper_helix_only_in_reference_and_initial() -> None:
    base = load_scenario("paper-helix")
    for n in ("hover", "figure-eight", "step", "spin"):
        sc = load_scenario(n)
        assert sc.plant == base.plant and sc.disturbance == base.disturbance and sc.control == base.control
        assert sc.reference.kind != "helix"


def test_sections_are_frozen() -> None:
    sc = load_scenario("paper-helix")
    with pytest.raises(dataclasses.FrozenInstanceError):
        sc.control.attitude_gains.k_I = 1.0  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        sc.plant = sc.plant  # type: ignore[misc]


def test_overrides_apply_and_raw_is_merged() -> None:
    sc = load_scenario(
        "paper-helix",
        [
            "control.attitude_gains.k_I=0.0",
            'reference.kind="hover"',
            "initial.offset=[1, 2, 3]",
            "control.attitude=geometric_pd",
            "plant.actuation=motors",
            "duration=12",
        ],
    )
    assert sc.control.attitude_gains.k_I == 0.0  # k_I = 0: the geometric PD, allowed
    assert sc.reference.kind == "hover" and sc.control.attitude == "geometric_pd"
    assert sc.initial.offset == (1.0, 2.0, 3.0) and sc.plant.actuation == "motors"
    assert sc.duration == 12.0
    assert sc.raw["control"]["attitude_gains"]["k_I"] == 0.0
    assert sc.raw["reference"]["kind"] == "hover"
    assert sc.raw["noise"]["omega_std"] == 0.0  # defaults are filled in
    assert sc.overrides[0] == "control.attitude_gains.k_I=0.0"


def test_apply_overrides_does_not_mutate_and_creates_tables() -> None:
    data = {"control": {"rate": 100.0}}
    out = apply_overrides(data, ["control.attitude_gains.k_P=3", "noise.omega_std=0.1"])
    assert data == {"control": {"rate": 100.0}}
    assert out["control"]["attitude_gains"]["k_P"] == 3 and out["noise"]["omega_std"] == 0.1


@pytest.mark.parametrize(
    "text, path, value",
    [
        ("a.b=1", ["a", "b"], 1),
        ("a.b = 0.5", ["a", "b"], 0.5),
        ('a="x"', ["a"], "x"),
        ("a=hover", ["a"], "hover"),
        ("a.b=[1,2,3]", ["a", "b"], [1, 2, 3]),
        ("a=true", ["a"], True),
    ],
)
def test_parse_override(text: str, path: list[str], value: object) -> None:
    assert parse_override(text) == (path, value)


@pytest.mark.parametrize("bad", ["noequals", "=3", "a.b=", "a..b=1", "a.b=[1,", "a=1 2"])
def test_malformed_override_is_refused(bad: str) -> None:
    with pytest.raises(ScenarioError, match="override"):
        apply_overrides({}, [bad])


def test_override_through_a_value_or_onto_a_section_is_refused() -> None:
    with pytest.raises(ScenarioError, match="not a section"):
        load_scenario("paper-helix", ["duration.x=1"])
    with pytest.raises(ScenarioError, match="is a section"):
        load_scenario("paper-helix", ["control.attitude_gains=1"])
    with pytest.raises(ScenarioError, match="sequence"):
        load_scenario("paper-helix", "duration=3")  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "override, needle",
    [
        (
            "control.attitude_gains.k_i=0",
            r"did you mean 'k_I'\?.*\[control\.attitude_gains\]|\[control\.attitude_gains\].*did you mean 'k_I'",
        ),
        ("contrl.rate=3", "did you mean 'control'"),
        ("reference.raduis=2", "did you mean 'radius'"),
        ('plant.integrater="paper"', "did you mean 'integrator'"),
    ],
)
def test_unknown_key_did_you_mean_names_the_section(override: str, needle: str) -> None:
    with pytest.raises(ScenarioError, match=needle):
        load_scenario("paper-helix", [override])


@pytest.mark.parametrize(
    "override, needles",
    [
        ('plant.integrator="lgv"', ["plant.integrator", "'paper'", "'lgvi'", "did you mean 'lgvi'"]),
        ('control.attitude="Geometric PID"', ["control.attitude", "a name"]),
        ("control.attitude=3", ["control.attitude", "a name"]),
        ("plant.actuation=motor", ["plant.actuation", "'wrench'", "'motors'"]),
        ("disturbance.kind=sine", ["disturbance.kind", "'none'", "'sinusoid'"]),
        ("reference.omega_d=fd", ["reference.omega_d", "'finite_difference'", "'analytic'"]),
        ('plant.physics_dt="a"', ["plant.physics_dt", "(0.0, 0.1]"]),
        ("plant.physics_dt=0", ["plant.physics_dt", "(0.0, 0.1]"]),
        ("plant.physics_dt=true", ["plant.physics_dt", "number"]),
        ("control.position_gains.max_tilt_deg=95", ["max_tilt_deg", "(0.0, 90.0)"]),
        ("control.attitude_gains.k_P=-1", ["k_P", "(0.0, inf]"]),
        ("control.attitude_gains.K=[1, 2]", ["control.attitude_gains.K", "3 numbers"]),
        ("control.attitude_gains.K=[1, -2, 3]", ["control.attitude_gains.K[1]"]),
        ("reference.position=[1, 2]", ["reference.position", "3 numbers"]),
        ("reference.waypoints=[[1, 2]]", ["reference.waypoints[0]"]),
        ("seed=-1", ["seed", "integer"]),
        ("control.rate=30", ["control.rate", "whole number", "plant.physics_dt"]),
        ("control.rate=200", ["control.rate", "<= 100"]),
        ("metrics_window=0", ["metrics_window", "(0.0, inf]"]),
        ("control.position_gains.min_thrust=200", ["min_thrust", "max_thrust"]),
        ("reference.spin_rate=1e9", ["reference.spin_rate"]),
    ],
)
def test_wrong_type_or_range_names_key_and_allowed(override: str, needles: list[str]) -> None:
    with pytest.raises(ScenarioError) as info:
        load_scenario("paper-helix", [override])
    for n in needles:
        assert n in str(info.value), (n, str(info.value))


def test_attitude_law_is_a_name_checked_by_the_registry() -> None:
    """geopid.scenario does not import companion: it checks the name's form; the law registry its value."""
    from companion.control.attitude.registry import CONTROLLER_NAMES, check_control

    sc = load_scenario("paper-helix", ["control.attitude=geometric_pdd"])
    assert sc.control.attitude == "geometric_pdd"
    with pytest.raises(ScenarioError) as info:
        check_control(sc.control)
    msg = str(info.value)
    assert "\n" not in msg and "control.attitude" in msg and "did you mean 'geometric_pd'" in msg
    assert all(repr(k) in msg for k in CONTROLLER_NAMES)
    for name in CONTROLLER_NAMES:
        assert check_control(load_scenario("paper-helix", [f"control.attitude={name}"]).control).name == name


def test_gain_condition_theorem_1() -> None:
    with pytest.raises(ScenarioError, match=r"k_D = 0.4 must exceed k_I = 0.5.*Theorem 1.*k_DI > 0"):
        load_scenario("paper-helix", ["control.attitude_gains.k_D=0.4"])
    with pytest.raises(ScenarioError, match="Theorem 1"):  # k_DI = 0 is not enough
        load_scenario("paper-helix", ["control.attitude_gains.k_D=0.5"])
    sc = load_scenario("paper-helix", ["control.attitude_gains.k_D=0.51"])
    assert sc.control.attitude_gains.k_DI == pytest.approx(0.01)


def test_gain_condition_lemma_1() -> None:
    with pytest.raises(ScenarioError, match=r"distinct positive.*Lemma 1"):
        load_scenario("paper-helix", ["control.attitude_gains.K=[1, 1, 2]"])
    with pytest.raises(ScenarioError, match=r"K\[0\]"):
        load_scenario("paper-helix", ["control.attitude_gains.K=[0, 1, 2]"])


def test_unknown_name_and_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="did you mean 'paper-helix'"):
        load_scenario("paper_helx")
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("duration = [")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_scenario(str(bad))


def test_file_path_and_minimal_file(tmp_path: Path) -> None:
    p = tmp_path / "mine.toml"
    p.write_text('duration = 5.0\nmetrics_window = 2.0\n[reference]\nkind = "hover"\n')
    sc = load_scenario(str(p))
    assert sc.name == "mine" and sc.reference.kind == "hover" and sc.duration == 5.0
    assert sc.control.attitude_gains.k_P == 8.0  # defaults = paper-helix gains
    p.write_text("[control]\nrate = 100.0\nratee = 3\n")
    with pytest.raises(ScenarioError, match=re.escape("mine.toml: control.ratee")):
        load_scenario(p)


def test_schema_every_section_has_a_dataclass_field() -> None:
    """Every schema key of a section is a field of its dataclass (no silently dropped key)."""
    from geopid.scenario import config as c

    pairs = {
        "plant": c.PlantConfig,
        "disturbance": c.DisturbanceConfig,
        "reference": c.ReferenceConfig,
        "initial": c.InitialConfig,
        "noise": c.NoiseConfig,
        "control": c.ControlConfig,
    }
    for sec, cls in pairs.items():
        names = {f.name for f in dataclasses.fields(cls)}
        assert set(SCHEMA[sec]) == names, sec
    assert set(SCHEMA["control"]["attitude_gains"]) == {f.name for f in dataclasses.fields(c.AttitudeGains)}
    assert set(SCHEMA["control"]["position_gains"]) == {f.name for f in dataclasses.fields(c.PositionGains)}
