"""Airframe files: the bundled frames follow PX4, and bad files fail naming the field.

Bad files are written to temporary TOML files from a valid base, one fault
each, and loaded through :func:`mixer.load_airframe` as a user would.
"""

from __future__ import annotations

import copy
import math
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mixer import Airframe, AirframeError, default_airframe, default_airframe_path, effectiveness_matrix, load_airframe

PAPER_J = np.diag([0.0820, 0.0845, 0.1377])
PAPER_M = 4.34


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (int, float)):
        return repr(float(v)) if isinstance(v, float) else str(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(v)


def to_toml(data: dict[str, Any]) -> str:
    """Serialise the airframe layout (top-level values, then [[rotor]] tables)."""
    lines = [f"{k} = {_toml_value(v)}" for k, v in data.items() if k != "rotor"]
    for rotor in data.get("rotor", []):
        lines.append("\n[[rotor]]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in rotor.items()]
    return "\n".join(lines) + "\n"


@pytest.fixture()
def base() -> dict[str, Any]:
    return tomllib.loads(default_airframe_path("quad_x").read_text())


def write(tmp_path: Path, data: dict[str, Any]) -> Path:
    p = tmp_path / "frame.toml"
    p.write_text(to_toml(data))
    return p


def test_serialiser_round_trips_the_bundled_file(tmp_path: Path, base: dict[str, Any]) -> None:
    assert load_airframe(write(tmp_path, base)) == default_airframe("quad_x")


# --------------------------------------------------------------------------
# Bundled frames
# --------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["quad_x", "hexa_x"])
def test_bundled_frames_carry_the_paper_rigid_body(name: str) -> None:
    af = default_airframe(name)
    assert af.mass == PAPER_M
    np.testing.assert_array_equal(af.inertia, PAPER_J)
    assert 0.4 <= af.weight / af.max_total_thrust <= 0.5  # hover at 40-50 % thrust
    assert 0.0 <= af.thr_mdl_fac <= 1.0


def _bearing_deg(p: tuple[float, float, float]) -> float:
    """Angle of a rotor from the nose, clockwise seen from above (FRD: atan2(y, x))."""
    return math.degrees(math.atan2(p[1], p[0])) % 360.0


def test_quad_x_follows_px4_numbering() -> None:
    af = default_airframe("quad_x")
    # 0 front-right, 1 rear-left, 2 front-left, 3 rear-right; 0 and 1 CCW (km > 0).
    assert [round(_bearing_deg(r.position)) for r in af.rotors] == [45, 225, 315, 135]
    assert [r.km > 0 for r in af.rotors] == [True, True, False, False]


def test_hexa_x_follows_px4_numbering() -> None:
    af = default_airframe("hexa_x")
    assert af.n_rotors == 6
    # PX4 hexa-X: 0 right, 1 left, 2 front-left, 3 rear-right, 4 front-right, 5 rear-left.
    assert [round(_bearing_deg(r.position)) for r in af.rotors] == [90, 270, 330, 150, 30, 210]
    ccw = {i for i, r in enumerate(af.rotors) if r.km > 0}
    assert ccw == {1, 3, 4}
    # Spin alternates going round the frame.
    order = sorted(range(6), key=lambda i: _bearing_deg(af.rotors[i].position))
    spins = [af.rotors[i].km > 0 for i in order]
    assert all(spins[k] != spins[(k + 1) % 6] for k in range(6))
    # Equal arms, equal rotors.
    np.testing.assert_allclose(np.linalg.norm(af.positions, axis=1), 0.30, atol=1e-6)
    assert len({r.ct for r in af.rotors}) == 1 and len({abs(r.km) for r in af.rotors}) == 1
    # The geometry is balanced: equal thrusts give no torque.
    np.testing.assert_allclose(effectiveness_matrix(af)[:3].sum(axis=1), 0.0, atol=1e-5)


def test_default_airframe_path_lists_bundled_frames() -> None:
    with pytest.raises(AirframeError, match="hexa_x"):
        default_airframe_path("octo_q")


def test_airframe_is_a_value() -> None:
    a, b = default_airframe("quad_x"), default_airframe("quad_x")
    assert a == b and hash(a) == hash(b)
    assert a != default_airframe("hexa_x")
    assert len({a, b, default_airframe("hexa_x")}) == 2
    with pytest.raises(ValueError):
        a.inertia[0, 0] = 1.0  # read-only: the frozen dataclass really is frozen


# --------------------------------------------------------------------------
# Faults, each naming its field
# --------------------------------------------------------------------------


@pytest.mark.parametrize("field", ["position", "axis", "ct", "km"])
def test_missing_rotor_field(tmp_path: Path, base: dict[str, Any], field: str) -> None:
    del base["rotor"][2][field]
    with pytest.raises(AirframeError, match=rf"rotor\[2\]: missing field '{field}'"):
        load_airframe(write(tmp_path, base))


@pytest.mark.parametrize("field", ["name", "mass", "inertia", "rotor"])
def test_missing_top_level_field(tmp_path: Path, base: dict[str, Any], field: str) -> None:
    del base[field]
    with pytest.raises(AirframeError, match=f"missing field '{field}'"):
        load_airframe(write(tmp_path, base))


def test_all_rotors_at_the_centre_is_not_invertible(tmp_path: Path, base: dict[str, Any]) -> None:
    for r in base["rotor"]:
        r["position"] = [0.0, 0.0, 0.0]
    with pytest.raises(AirframeError, match="rank < 4"):
        load_airframe(write(tmp_path, base))


def test_all_rotors_spinning_the_same_way_cannot_yaw(tmp_path: Path, base: dict[str, Any]) -> None:
    for r in base["rotor"]:
        r["km"] = 0.05
    with pytest.raises(AirframeError, match="km signs"):
        load_airframe(write(tmp_path, base))


def test_rotors_on_one_line_cannot_pitch(tmp_path: Path, base: dict[str, Any]) -> None:
    for r, y in zip(base["rotor"], (0.2, -0.2, -0.1, 0.1)):
        r["position"] = [0.0, y, 0.0]
    with pytest.raises(AirframeError, match="rank < 4"):
        load_airframe(write(tmp_path, base))


def test_nearly_centred_rotors_are_rejected_whatever_the_scale(tmp_path: Path, base: dict[str, Any]) -> None:
    # The rank test is relative: 1e-10 m arms on 25 N rotors are singular in
    # practice even though the torque rows are above an absolute 1e-9.
    for r in base["rotor"]:
        r["position"] = [1e-10 * math.copysign(1.0, x) for x in r["position"][:2]] + [0.0]
    with pytest.raises(AirframeError, match="rank < 4"):
        load_airframe(write(tmp_path, base))


def test_a_small_sound_frame_is_accepted(tmp_path: Path, base: dict[str, Any]) -> None:
    # A 30 g micro quad: 4 cm arms, 0.15 N rotors, tiny yaw moments.
    base.update(mass=0.03, inertia=[1.4e-5, 1.4e-5, 2.2e-5])
    for r in base["rotor"]:
        r["position"] = [0.04 * math.copysign(1.0, x) / math.sqrt(2) for x in r["position"][:2]] + [0.0]
        r["ct"] = 0.15
        r["km"] = math.copysign(0.005, r["km"])
    af = load_airframe(write(tmp_path, base))
    assert af.n_rotors == 4


def test_millimetres_given_as_metres(tmp_path: Path, base: dict[str, Any]) -> None:
    base["rotor"][1]["position"] = [-212.132, -212.132, 0.0]
    with pytest.raises(AirframeError, match=r"rotor\[1\]\.position.*mm given as m"):
        load_airframe(write(tmp_path, base))


@pytest.mark.parametrize(
    ("path", "value", "field"),
    [
        (("mass",), "heavy", "mass"),
        (("mass",), "4.34", "mass"),
        (("mass",), True, "mass"),
        (("mass",), -1.0, "mass"),
        (("name",), 7, "name"),
        (("inertia",), "big", "inertia"),
        (("inertia",), [0.08, "0.08", 0.13], "inertia"),
        (("inertia",), [0.08, 0.08], "inertia"),
        (("inertia",), [[1.0, 2.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], "symmetric positive definite"),
        (("inertia",), [0.08, -0.08, 0.13], "symmetric positive definite"),
        (("thr_mdl_fac",), "x", "thr_mdl_fac"),
        (("thr_mdl_fac",), 1.5, "thr_mdl_fac"),
        (("motor_time_constant",), -0.01, "motor_time_constant"),
        (("gravity",), "g", "gravity"),
        (("rotor", 0, "position"), "front", r"rotor\[0\]\.position"),
        (("rotor", 0, "position"), [0.2, 0.2], r"rotor\[0\]\.position"),
        (("rotor", 0, "position"), [0.2, True, 0.0], r"rotor\[0\]\.position"),
        (("rotor", 3, "axis"), [0.0, 0.0, 0.0], r"rotor\[3\]\.axis"),
        (("rotor", 1, "ct"), "25", r"rotor\[1\]\.ct"),
        (("rotor", 1, "ct"), 0.0, r"rotor\[1\]\.ct"),
        (("rotor", 2, "km"), "cw", r"rotor\[2\]\.km"),
        (("rotor", 2, "km"), False, r"rotor\[2\]\.km"),
        (("rotor", 2, "km"), 5.0, r"rotor\[2\]\.km"),
    ],
)
def test_wrong_values_and_types(
    tmp_path: Path, base: dict[str, Any], path: tuple[Any, ...], value: Any, field: str
) -> None:
    target = base
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = value
    with pytest.raises(AirframeError, match=field):
        load_airframe(write(tmp_path, base))


def test_unknown_fields_are_reported(tmp_path: Path, base: dict[str, Any]) -> None:
    bad = copy.deepcopy(base)
    bad["masss"] = 4.0
    with pytest.raises(AirframeError, match="masss"):
        load_airframe(write(tmp_path, bad))
    bad = copy.deepcopy(base)
    bad["rotor"][0]["diameter"] = 0.25
    with pytest.raises(AirframeError, match=r"rotor\[0\].*diameter"):
        load_airframe(write(tmp_path, bad))


def test_too_few_rotors(tmp_path: Path, base: dict[str, Any]) -> None:
    base["rotor"] = base["rotor"][:3]
    with pytest.raises(AirframeError, match="rotor: at least 4"):
        load_airframe(write(tmp_path, base))


def test_rotors_too_weak_to_lift_the_weight(tmp_path: Path, base: dict[str, Any]) -> None:
    base["mass"] = 12.0  # 117.7 N against 4 x 25 N
    with pytest.raises(AirframeError, match=r"check ct \(N\) and mass \(kg\)"):
        load_airframe(write(tmp_path, base))


def test_unreadable_and_invalid_files(tmp_path: Path) -> None:
    with pytest.raises(AirframeError, match="cannot read"):
        load_airframe(tmp_path / "missing.toml")
    p = tmp_path / "broken.toml"
    p.write_text("mass = = 4\n")
    with pytest.raises(AirframeError, match="not valid TOML"):
        load_airframe(p)


def test_axis_is_normalised(tmp_path: Path, base: dict[str, Any]) -> None:
    for r in base["rotor"]:
        r["axis"] = [0.0, 0.0, -2.0]
    af = load_airframe(write(tmp_path, base))
    np.testing.assert_allclose(af.axes, np.tile([0.0, 0.0, -1.0], (4, 1)))
    assert isinstance(af, Airframe)
