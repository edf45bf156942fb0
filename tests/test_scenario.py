"""Scenario files: the shipped paper scenarios, validation messages, and a TOML round trip."""

from __future__ import annotations

import numpy as np
import pytest

from cplx_marl.errors import FormationError, ScenarioError
from cplx_marl.formation import Formation
from cplx_marl.formation3d import Formation3D
from cplx_marl.maneuver import Maneuver, Maneuver3D
from cplx_marl.paper import PAPER_EPS as EPS
from cplx_marl.paper import PAPER_R as R  # eq. (sj1)
from cplx_marl.scenario import Scenario, list_scenarios, load_scenario, parse_scenario

S6_FOLLOWERS = np.array([55 / 8 + 127j / 8, 92 / 13 + 517j / 26, 127 / 32 + 577j / 32])

MINIMAL = """
name = "tiny"

[formation]
dim = 2
n_leaders = 3
nominal_positions = [[1, 1], [-2, 3], [-2, -1], [-5, -1], [-5, 3], [-8, 1]]
neighbors = [[3, 1, 2], [4, 0, 1], [5, 3, 4]]

[control]
follower_law = "ff1"
follower_gain_ff1 = 2.0
follower_gain_ff3 = 0.0

[simulation]
dt = 0.01
duration = 3.0
integrator = "exact"

[maneuver]
rotation_deg = 0.0

[[maneuver.segment]]
kind = "rotation"
start = 0.0
end = 2.0
to_deg = 90.0
"""


def load_text(tmp_path, text: str, name: str = "case.toml") -> Scenario:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return load_scenario(path)


def expect_error(tmp_path, text: str, *fragments: str) -> str:
    with pytest.raises(ScenarioError) as err:
        load_text(tmp_path, text)
    msg = str(err.value)
    assert msg.startswith("case.toml: "), msg
    for frag in fragments:
        assert frag in msg, msg
    return msg


# ---------------------------------------------------------------- shipped scenarios
def test_shipped_scenarios_are_listed_and_load():
    names = list_scenarios()
    assert {"paper_2d", "paper_3d"} <= set(names)
    for name in names:
        sc = load_scenario(name)
        assert sc.name == name and sc.description
        assert sc.duration >= sc.maneuver.end_time and sc.source.endswith(f"{name}.toml")


def test_paper_2d_is_the_papers_example():
    sc = load_scenario("paper_2d")
    assert sc.dim == 2 and isinstance(sc.formation, Formation)
    assert isinstance(sc.maneuver, Maneuver)
    np.testing.assert_array_equal(sc.formation.r, R)
    np.testing.assert_array_equal(sc.formation.neighbors, [[1, 2], [0, 1], [3, 4]])
    assert (sc.alpha_1, sc.alpha_2, sc.dt, sc.duration) == (2.0, 140.0, 0.01, 10.0)
    assert (sc.integrator, sc.follower_law) == ("exact", "ff3")
    # The shape at 6 s is s(6) of eq. (s6), followers by eq. (sha).
    s = sc.maneuver.shape(6.0)
    np.testing.assert_allclose(s[:3], [5 + 17.5j, 6.5 + 18.5j, 8 + 17j], atol=0)
    np.testing.assert_allclose(s[3:], S6_FOLLOWERS, atol=1e-12)
    # Timing of the paper's text: rotation 2-6 s by 60 deg, scale 4-5 s, shape 5-6 s.
    par = sc.maneuver.parameters(np.array([2.0, 4.0, 5.0, 6.0]))
    np.testing.assert_allclose(par.theta, np.r_[0, 0.5, 0.896484375, 1] * np.pi / 3, atol=1e-12)
    np.testing.assert_allclose(par.h, [1, 1, 0.5, 0.5])
    # alpha_2 is above the gain bound (fgh3) for this maneuver.
    bound = sc.formation.xi * (np.sqrt(2) + sc.maneuver.max_leader_speed()) * sc.m
    assert sc.alpha_2 >= bound


def test_paper_2d_shapes_are_admissible_and_start_at_r():
    sc = load_scenario("paper_2d")
    t = np.arange(0, sc.duration + sc.dt / 2, sc.dt)
    assert np.max(np.abs(sc.maneuver.shape(t) @ sc.formation.W_f.T)) < 1e-12
    np.testing.assert_allclose(sc.maneuver.targets(0.0)[0], R, atol=1e-13)
    p0 = sc.initial_positions()
    np.testing.assert_allclose(p0 - R, sc.initial_offsets, atol=1e-13)
    assert np.all(np.abs(sc.initial_offsets) > 0.5) and np.all(np.abs(sc.initial_offsets) < 1.5)


def test_paper_2d_targets_keep_agents_apart():
    sc = load_scenario("paper_2d")
    p, _ = sc.maneuver.targets(np.linspace(0, sc.duration, 1601))
    d = np.abs(p[:, :, None] - p[:, None, :])
    d[:, range(6), range(6)] = np.inf
    assert d.min() > 0.5


def test_paper_3d_is_the_papers_configuration():
    sc = load_scenario("paper_3d")
    assert sc.dim == 3 and isinstance(sc.formation, Formation3D)
    assert isinstance(sc.maneuver, Maneuver3D) and sc.formation.plane == "a"
    np.testing.assert_array_equal(sc.formation.q, np.c_[R.real, R.imag, EPS])
    assert sc.initial_offsets.shape == (6, 3)
    t = np.linspace(0, sc.duration, 801)
    p, tau = sc.formation.split(sc.maneuver.shape(t))
    assert np.max(np.abs(p @ sc.formation.xy.W_f.T)) < 1e-12
    assert np.max(np.abs(tau @ sc.formation.M_f.T)) < 1e-12
    x, _ = sc.maneuver.targets(t)
    d = np.linalg.norm(x[:, :, None] - x[:, None, :], axis=-1)
    d[:, range(6), range(6)] = np.inf
    assert d.min() > 1.0
    np.testing.assert_allclose(sc.initial_positions(), sc.formation.q + sc.initial_offsets)
    bound = sc.formation.xi_u * (np.sqrt(2) + sc.maneuver.max_leader_speed()) * sc.m
    assert sc.alpha_2 >= bound


# ---------------------------------------------------------------- round trip
@pytest.mark.parametrize("name", ["paper_2d", "paper_3d"])
def test_round_trip_through_a_file(tmp_path, name):
    sc = load_scenario(name)
    text = sc.to_toml()
    again = load_text(tmp_path, text, name=f"{name}_copy.toml")
    assert again.to_toml() == text
    for field in (
        "name",
        "description",
        "dim",
        "alpha_1",
        "alpha_2",
        "dt",
        "duration",
        "integrator",
        "follower_law",
    ):
        assert getattr(again, field) == getattr(sc, field)
    np.testing.assert_array_equal(again.initial_offsets, sc.initial_offsets)
    assert again.maneuver.segments == sc.maneuver.segments
    t = np.linspace(0, sc.duration, 97)
    np.testing.assert_array_equal(again.maneuver.targets(t)[0], sc.maneuver.targets(t)[0])


def test_minimal_file_uses_defaults(tmp_path):
    sc = load_text(tmp_path, MINIMAL)
    np.testing.assert_array_equal(sc.initial_offsets, np.zeros(6))
    np.testing.assert_allclose(sc.maneuver.targets(2.5)[0], 1j * R, atol=1e-13)
    assert parse_scenario(MINIMAL.replace('name = "tiny"\n', ""), source="x/y/z.toml").name == "z"


# ---------------------------------------------------------------- validation
@pytest.mark.parametrize(
    ("old", "new", "fragments"),
    [
        ('name = "tiny"', 'name = "tiny"\nnmae = "typo"', ["nmae: unknown key 'nmae'"]),
        ("dt = 0.01", "dt = 0.01\nstep = 0.1", ["simulation.step: unknown key 'step'"]),
        ("to_deg = 90.0", "to_deg = 90.0\ntoo = 1", ["maneuver.segment[0].too: unknown key"]),
        ("[3, 1, 2]", "[3, 1, 9]", ["formation.neighbors[0][2]", "neighbour 9", "0..5"]),
        ("[4, 0, 1]", "[1, 0, 2]", ["formation.neighbors[1][0]", "1 is not a follower"]),
        ("[5, 3, 4]", "[4, 3, 2]", ["formation.neighbors[2]", "follower 4 is listed twice"]),
        ("[5, 3, 4]", "[5, 3, 4.5]", ["formation.neighbors[2][2]", "must be an integer"]),
        ("dt = 0.01", 'dt = "fast"', ["simulation.dt: must be a number"]),
        ("dt = 0.01", "dt = -0.01", ["simulation.dt", "must be > 0"]),
        ("duration = 3.0", "duration = 1.0", ["simulation.duration", "ends at 2 s"]),
        ('integrator = "exact"', 'integrator = "leapfrog"', ["simulation.integrator", "leapfrog"]),
        ('follower_law = "ff1"', 'follower_law = "ff2"', ["control.follower_law", "ff2"]),
        (
            "follower_gain_ff1 = 2.0",
            "follower_gain_ff1 = 0",
            ["control.follower_gain_ff1", "must be > 0"],
        ),
        ("follower_gain_ff3 = 0.0\n", "", ["control.follower_gain_ff3: missing key"]),
        ("dim = 2", "dim = 4", ["formation.dim: must be 2 or 3"]),
        ("dim = 2", "dim = 2\nplane = 'a'", ["formation.plane", "only 3-D"]),
        ("n_leaders = 3", "n_leaders = 6", ["formation.n_leaders"]),
        ("[-8, 1]]", "[-8, 1, 0]]", ["formation.nominal_positions[5]", "[x, y]"]),
        ("to_deg = 90.0", "to_deg = 90.0\nto = 1.0", ["maneuver.segment[0]", "exactly one"]),
        ('kind = "rotation"', 'kind = "twist"', ["maneuver.segment[0].kind", "twist"]),
        ("end = 2.0", "end = 0.0", ["maneuver.segment[0]", "must end after it starts"]),
        (
            "rotation_deg = 0.0",
            "rotation_deg = 0.0\nrotation = 0.0",
            ["maneuver.rotation_deg", "not both"],
        ),
        ("rotation_deg = 0.0", "scale = -1.0", ["maneuver.scale", "positive"]),
    ],
)
def test_validation_errors_name_the_key(tmp_path, old, new, fragments):
    assert old in MINIMAL
    expect_error(tmp_path, MINIMAL.replace(old, new, 1), *fragments)


def test_collocated_neighbours_in_a_file(tmp_path):
    text = MINIMAL.replace("[-5, -1], [-5, 3]", "[-2, 3], [-5, 3]")
    msg = expect_error(
        tmp_path, text, "formation:", "follower 3 is collocated with its neighbour 1"
    )
    assert "eq. weight" in msg


def test_wrong_shape_length(tmp_path):
    seg = '\n[[maneuver.segment]]\nkind = "shape"\nstart = 0.0\nend = 1.0\nto = [[1, 1], [2, 2]]\n'
    expect_error(
        tmp_path, MINIMAL + seg, "maneuver.segment[1].to", "must list 3 or 6 points", "got 2"
    )


def test_full_shape_with_wrong_followers_in_a_file(tmp_path):
    seg = (
        '\n[[maneuver.segment]]\nkind = "shape"\nstart = 0.0\nend = 1.0\n'
        "to = [[1, 1], [-2, 3], [-2, -1], [-5, -1], [-5, 3], [-8, 2]]\n"
    )
    expect_error(tmp_path, MINIMAL + seg, "maneuver:", "segment 1 (shape", "follower 5 by 1")


def test_overlapping_segments_in_a_file(tmp_path):
    seg = '\n[[maneuver.segment]]\nkind = "rotation"\nstart = 1.0\nend = 3.0\nto = 0.5\n'
    expect_error(
        tmp_path,
        MINIMAL + seg,
        "maneuver:",
        "segment 0 (rotation, 0..2 s)",
        "segment 1 (rotation, 1..3 s)",
        "overlap",
    )


def test_singular_3d_plane_is_reported(tmp_path):
    text = load_scenario("paper_3d").to_toml().replace('plane = "a"', 'plane = "c"')
    with pytest.raises(ScenarioError, match=r"case\.toml: formation: roll plane c"):
        load_text(tmp_path, text)


def test_bad_toml_and_missing_files(tmp_path):
    expect_error(tmp_path, "[formation\n", "not valid TOML")
    with pytest.raises(ScenarioError, match="paper_2d"):
        load_scenario("no_such_scenario")
    assert issubclass(ScenarioError, FormationError) and issubclass(ScenarioError, ValueError)


def test_non_utf8_file_and_non_path_argument(tmp_path):
    bad = tmp_path / "latin1.toml"
    bad.write_bytes('name = "caf\xe9"\n'.encode("latin-1"))
    with pytest.raises(ScenarioError, match=r"latin1\.toml: not a UTF-8 text file"):
        load_scenario(bad)
    with pytest.raises(ScenarioError, match="123: a scenario is a shipped name .*got a int"):
        load_scenario(123)


def test_direct_construction_is_validated():
    sc = load_scenario("paper_2d")
    kwargs = {
        f: getattr(sc, f)
        for f in (
            "name",
            "description",
            "dim",
            "formation",
            "maneuver",
            "alpha_1",
            "alpha_2",
            "dt",
            "duration",
            "integrator",
            "follower_law",
            "initial_offsets",
        )
    }
    with pytest.raises(ScenarioError, match=r"initial_offsets.*shape \(6,\)"):
        Scenario(**{**kwargs, "initial_offsets": np.zeros(5)})
    with pytest.raises(ScenarioError, match="alpha_2"):
        Scenario(**{**kwargs, "alpha_2": -1.0})
    with pytest.raises(ScenarioError, match="Formation3D"):
        Scenario(**{**kwargs, "dim": 3})
    assert not sc.initial_offsets.flags.writeable
