"""Adversarial input to formation_maneuver_v0: every outcome is a clear error or a finite run.

Hypothesis draws env arguments (wrong types, NaN/inf, negative, unknown names, invalid
combinations), actions (shapes, dtypes, NaN/inf, complex, huge), seeds and broken scenario
files. Each example must end either in a ``ValueError`` subclass of the package
(:class:`~cplx_marl.errors.FormationError`: ``ConfigError``, ``ActionError``,
``ScenarioError``) whose message names the argument, agent or file, or in a run (reset and a
few steps) whose observations, rewards, infos and state are finite -- never another
exception, a hang or a silent non-finite value. Runs are tiny (``max_cycles <= 3``).

The sub-cases that once failed (huge-but-finite arguments and scenario values, seeds such as
-1 or 1.5, ``num_formations`` NaN/None, passage-only arguments given with ``task="track"``)
have their own functions at the end.
"""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, event, given, settings
from hypothesis import strategies as st

from cplx_marl.envs import formation_maneuver_v0 as fm
from cplx_marl.envs.vector import make_sb3_vec_env
from cplx_marl.errors import FormationError
from cplx_marl.scenario import load_scenario

NAN, INF = float("nan"), float("inf")

#: Each example is small, but building an env takes a few ms: keep the counts modest and
#: skip the deadline (CI machines are shared). Shrinking stays on for real failures.
FAST = settings(
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)
#: For the huge-value cases: fewer examples, no shrinking (each example builds an env).
PENDING = settings(
    max_examples=15,
    deadline=None,
    phases=[Phase.explicit, Phase.generate],
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)

#: Huge but finite numbers: pending in the configuration code, drawn only by *_pending tests.
HUGE = [1e200, 1e300, 1.7e308]

# ---------------------------------------------------------------------- strategies
BAD_TYPES = st.sampled_from(["1", b"1", [1.0], (1.0,), {"a": 1}, 1j, object()])
NON_FINITE = st.sampled_from([NAN, INF, -INF])


def _real(lo: float, hi: float, *, optional: bool = False, huge: bool = False):
    """Numbers for a real argument: in range, out of range, non-finite, wrong types."""
    good = st.one_of(
        st.floats(lo, hi),
        st.integers(int(math.ceil(lo)), int(hi)),
        st.sampled_from([np.float32(0.5), np.float64(hi), np.int64(1)]),
    )
    bad = st.one_of(st.floats(-1e3, 0.0), NON_FINITE, BAD_TYPES, st.just(True))
    parts = (
        [good, bad] + ([st.none()] if optional else []) + ([st.sampled_from(HUGE)] if huge else [])
    )
    return st.one_of(*parts)


def _choice(*good, bad=("bogus", 1, None, "")):
    return st.sampled_from(list(good) + list(bad))


BASES = [
    {},
    {"followers": "agents"},
    {"task": "passage"},
    {"task": "passage", "followers": "agents", "leaders": "scripted"},
    {"leader_action": "maneuver"},
    {"scenario": "paper_3d", "followers": "agents"},
    {"scenario": "paper_3d", "task": "passage"},
    {"follower_law": "stress_ff", "followers": "agents"},
]


def argument_pool(huge: bool = False) -> dict:
    """Per argument of ``parallel_env``: a strategy of right and wrong values."""
    opt = dict(optional=True, huge=huge)
    return {
        "scenario": _choice("paper_2d", "paper_3d", bad=("no_such_scenario", 3, "", None)),
        "task": _choice("track", "passage"),
        "leaders": _choice("agents", "scripted"),
        "leader_action": _choice("velocity", "maneuver"),
        "followers": _choice("analytical", "agents"),
        "follower_law": _choice(
            None,
            "ff1",
            "ff3",
            "barycentric",
            "barycentric_ff",
            "stress",
            "stress_ff",
            bad=("ff9", 1),
        ),
        "follower_gain": _real(0.0, 200.0, **opt),
        "dt": st.one_of(
            st.floats(0.002, 0.2),
            st.floats(-1.0, 0.0),
            NON_FINITE,
            BAD_TYPES,
            st.none(),
            *([st.sampled_from(HUGE)] if huge else []),
        ),
        "substeps": st.one_of(st.integers(-2, 3), st.sampled_from([1.5, "2", None, True])),
        "max_cycles": st.one_of(st.integers(-1, 3), st.sampled_from([2.5, "3", True, NAN])),
        "max_leader_speed": _real(0.0, 20.0, **opt),
        "max_follower_speed": _real(0.0, 50.0, **opt),
        "max_scale_rate": _real(0.0, 2.0, huge=huge),
        "max_rotation_rate": _real(0.0, 2.0, huge=huge),
        "max_shape_rate": _real(0.0, 2.0, huge=huge),
        "scale_bounds": st.sampled_from(
            [
                (0.2, 3.0),
                (0.5, 2.0),
                (1.0, 2.0),
                (2.0, 0.5),
                (0.1,),
                "ab",
                None,
                (NAN, 2.0),
                (0.1, INF),
                (-1.0, 2.0),
            ]
        ),
        "initial_noise": _real(0.0, 1.0, huge=huge),
        "observation_noise": _real(0.0, 1.0, huge=huge),
        "safety_radius": _real(0.0, 3.0, **opt),
        "terminate_on_collision": st.sampled_from([False, True, 0, "yes", None]),
        "reward_weights": st.sampled_from(
            [
                None,
                {},
                {"tracking": 2.0},
                {"bogus": 1.0},
                {"collision": -1.0},
                {"effort": NAN},
                "x",
                [1.0],
                {"success": "a"},
            ]
            + ([{"collision": h} for h in HUGE] if huge else [])
        ),
        "render_mode": st.sampled_from([None, "bogus", 3]),
        "gap_width": _real(0.0, 10.0, **opt),  # passage only
        "start_spread": _real(0.0, 5.0, **opt),  # passage only
        "speed": st.just(1.0),  # unknown names
        "max_cycle": st.just(3),
    }


@st.composite
def arguments(draw, huge: bool = False, max_changes: int = 2):
    """Keyword arguments of ``parallel_env``: a valid base config with up to
    ``max_changes`` arguments set to drawn (right or wrong) values, ``max_cycles`` small."""
    kw = dict(draw(st.sampled_from(BASES)))
    pool = argument_pool(huge)
    names = draw(st.lists(st.sampled_from(sorted(pool)), max_size=max_changes, unique=True))
    for name in names:
        kw[name] = draw(pool[name])
    kw.setdefault("max_cycles", 3)
    return kw


def ignored_with_track(kw: dict) -> bool:
    """Passage-only arguments given with task='track' (pending: they are ignored today)."""
    return kw.get("task", "track") == "track" and ("gap_width" in kw or "start_spread" in kw)


def has_huge(value) -> bool:
    if isinstance(value, dict):
        return any(has_huge(v) for v in value.values())
    return isinstance(value, float) and math.isfinite(value) and abs(value) >= 1e200


# ---------------------------------------------------------------------- checks
def _finite_numbers(obj, where: str) -> None:
    """Every number in obs/rewards/infos (nested dicts, arrays, scalars) is finite."""
    if isinstance(obj, dict):
        for k, v in obj.items():
            _finite_numbers(v, f"{where}[{k!r}]")
    elif isinstance(obj, np.ndarray):
        assert np.all(np.isfinite(obj)), f"non-finite values in {where}: {obj}"
    elif isinstance(obj, bool | np.bool_):
        pass
    elif isinstance(obj, int | float | np.number):
        assert math.isfinite(obj), f"non-finite {where}: {obj}"


def _run(env, seed=0, actions=None) -> None:
    obs, infos = env.reset(seed=seed)
    _finite_numbers(obs, "obs")
    _finite_numbers(infos, "infos")
    for _ in range(3):
        if not env.agents:
            break
        if actions == "saturated":  # +-1 in every entry: the largest speeds the box allows
            acts = {
                a: np.where(np.arange(env.action_space(a).shape[0]) % 2, 1.0, -1.0)
                for a in env.agents
            }
        else:
            acts = actions or {a: np.zeros(env.action_space(a).shape) for a in env.agents}
        obs, rewards, term, trunc, infos = env.step(acts)
        for name, part in (("obs", obs), ("rewards", rewards), ("infos", infos)):
            _finite_numbers(part, name)
        assert np.all(np.isfinite(env.state()))


def _names_one_of(exc: BaseException, names) -> None:
    msg = str(exc)
    assert any(str(n) in msg for n in names), f"message does not name any of {names}: {msg}"


def check_config(kw: dict) -> None:
    """Build, reset and step; a FormationError must name one of the arguments given."""
    try:
        env = fm.parallel_env(**kw)
    except FormationError as exc:
        event(f"refused: {type(exc).__name__}")
        _names_one_of(exc, list(kw) + [kw.get("scenario")])
        return
    try:
        _run(env, actions="saturated")
        event("ran")
    except FormationError as exc:  # e.g. a config that builds but cannot start a task
        event(f"refused at run: {type(exc).__name__}")
        _names_one_of(exc, list(kw))


# ---------------------------------------------------------------------- config
@FAST
@given(arguments())
def test_env_arguments_give_a_clear_error_or_a_finite_run(kw):
    if ignored_with_track(kw):
        kw = {k: v for k, v in kw.items() if k not in ("gap_width", "start_spread")}
    check_config(kw)


# ---------------------------------------------------------------------- actions
ENV_KINDS = {
    "velocity": dict(followers="agents", max_cycles=3),
    "maneuver": dict(leader_action="maneuver", max_shape_rate=0.5, max_cycles=3),
    "passage3d": dict(task="passage", scenario="paper_3d", followers="agents", max_cycles=3),
}
_ENVS: dict[str, object] = {}


def _env(kind: str):
    if kind not in _ENVS:
        _ENVS[kind] = fm.parallel_env(**ENV_KINDS[kind])
    return _ENVS[kind]


def one_action(size: int):
    """An action for an agent with ``size`` entries: valid, or broken in one way."""
    good = st.lists(st.floats(-1e308, 1e308), min_size=size, max_size=size).map(np.array)
    return st.one_of(
        good,
        good.map(lambda a: a.astype(np.float32)),
        st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=size, max_size=size).map(
            np.array
        ),
        st.sampled_from([k for k in range(5) if k != size]).map(np.zeros),  # wrong length
        st.just(np.zeros((size, 1))),
        st.just(np.zeros((1, size))),
        st.just(np.float64(0.3)),
        good.map(lambda a: a.astype(complex) + 1j),
        good.map(lambda a: a.astype(object)),
        good.map(lambda a: a.astype(str)),
        st.just(np.zeros(size, dtype=bool)),
        st.just(np.arange(size)),
        st.just([0.0] * size),
        st.just(None),
        st.just("go"),
        st.just({"a": 1}),
    )


@st.composite
def action_dicts(draw, env):
    agents = list(env.possible_agents)
    acts = {a: draw(one_action(env.action_space(a).shape[0])) for a in agents}
    if draw(st.booleans()) and draw(st.booleans()):
        del acts[draw(st.sampled_from(agents))]
    if draw(st.integers(0, 9)) == 0:
        acts[draw(st.sampled_from(["leader_9", "bob", 3]))] = np.zeros(2)
    return acts


@FAST
@given(st.data())
@pytest.mark.parametrize("kind", list(ENV_KINDS))
def test_actions_give_an_error_naming_the_agent_or_a_finite_step(kind, data):
    env = _env(kind)
    env.reset(seed=0)
    acts = data.draw(action_dicts(env))
    before = env.x.copy()
    try:
        obs, rewards, _, _, infos = env.step(acts)
    except FormationError as exc:
        _names_one_of(exc, [repr(a) for a in acts] + [repr(a) for a in env.agents])
        np.testing.assert_array_equal(env.x, before)  # nothing applied
        env.step({a: np.zeros(env.action_space(a).shape) for a in env.agents})  # usable
        return
    for name, part in (("obs", obs), ("rewards", rewards), ("infos", infos)):
        _finite_numbers(part, name)


@FAST
@given(st.data())
def test_aec_actions_give_an_error_naming_the_agent_or_a_finite_step(data):
    env = fm.env(followers="agents", max_cycles=3)
    env.reset(seed=0)
    for _ in range(4):
        agent = env.agent_selection
        _, _, term, trunc, _ = env.last()
        if term or trunc:
            env.step(None)
            continue
        action = data.draw(one_action(env.action_space(agent).shape[0]))
        try:
            env.step(action)
        except FormationError as exc:
            _names_one_of(exc, [repr(agent)])
            assert env.agent_selection == agent
            env.step(np.zeros(env.action_space(agent).shape))  # the env stays usable
        obs, reward, *_ = env.last()
        _finite_numbers(obs, "obs")
        _finite_numbers(reward, "reward")


_VENVS: dict[str, object] = {}


@FAST
@given(st.data())
def test_vector_env_actions_give_a_clear_error_or_a_finite_step(data):
    if "v" not in _VENVS:
        _VENVS["v"] = make_sb3_vec_env("leader", 2, seed=0, max_cycles=3)
        _VENVS["v"].reset()
    venv = _VENVS["v"]
    n, d = venv.num_envs, venv.action_space.shape[0]
    shape = data.draw(st.sampled_from([(n, d), (d, n), (n * d,), (n,), (n, d, 1), ()]))
    base = data.draw(
        st.sampled_from(
            ["float", "float32", "int", "complex", "object", "str", "bool", "nan", "inf", "huge"]
        )
    )
    a = np.full(shape, 0.5)
    a = {
        "float": a,
        "float32": a.astype(np.float32),
        "int": a.astype(int),
        "complex": a + 1j,
        "object": a.astype(object),
        "str": a.astype(str),
        "bool": a > 0,
        "nan": a * NAN,
        "inf": a * INF,
        "huge": a * 1e308,
    }[base]
    try:
        obs, rewards, _, infos = venv.step(a)
    except FormationError as exc:
        assert "FormationVecEnv" in str(exc) and (
            "actions" in str(exc) or "action of sub-env" in str(exc)
        )
        venv.step(np.zeros((n, d)))
        return
    assert np.all(np.isfinite(obs)) and np.all(np.isfinite(rewards))
    _finite_numbers({str(i): info for i, info in enumerate(infos)}, "infos")


# ---------------------------------------------------------------------- seeds
GOOD_SEEDS = st.one_of(
    st.none(),
    st.integers(0, 2**128),
    st.integers(0, 2**31).map(np.int64),
    st.integers(0, 255).map(np.uint8),
)
PENDING_SEEDS = st.one_of(
    st.integers(-(2**70), -1),
    st.floats(allow_nan=True),
    st.sampled_from([True, False, "3", [1.5], 1j]),
)


@FAST
@given(GOOD_SEEDS)
def test_valid_seeds_reset_reproducibly(seed):
    env = fm.parallel_env(max_cycles=3)
    _run(env, seed)
    if seed is not None:
        a = env.reset(seed=seed)[0]
        b = env.reset(seed=seed)[0]
        np.testing.assert_array_equal(a["leader_0"], b["leader_0"])


# ---------------------------------------------------------------------- scenario files
_BASE = "\n".join(
    line.split("#")[0].rstrip() if '"' not in line else line
    for line in load_scenario("paper_2d").to_toml().splitlines()
)
_LINES = [line for line in _BASE.splitlines() if line.strip()]
VALUES = [
    '"text"',
    "true",
    "[]",
    "[1]",
    "[[1, 2]]",
    "[[1, 2], [3]]",
    "nan",
    "inf",
    "-inf",
    "-1",
    "0",
    "2.5",
    "{ a = 1 }",
    '[["a", "b"]]',
    "[1, 2, 3, 4, 5, 6, 7]",
]


@st.composite
def broken_scenarios(draw, huge: bool = False) -> tuple[str, bytes]:
    """``(file name, bytes)`` of a paper_2d scenario broken in one or two ways."""
    lines = list(_LINES)
    if huge:  # one numeric value made huge (or tiny), the file otherwise valid
        i = draw(st.sampled_from(_NUMERIC))
        key = lines[i].split("=")[0]
        lines[i] = f"{key}= {draw(st.sampled_from(HUGE_VALUES))}"
        return "huge.toml", ("\n".join(lines) + "\n").encode()
    for _ in range(draw(st.integers(1, 2))):
        if not lines:
            break
        kind = draw(st.sampled_from(["delete", "value", "duplicate", "unknown", "truncate"]))
        i = draw(st.integers(0, len(lines) - 1))
        if kind == "delete":
            del lines[i]
        elif kind == "value" and "=" in lines[i]:
            key = lines[i].split("=")[0]
            lines[i] = f"{key}= {draw(st.sampled_from(VALUES))}"
        elif kind == "duplicate":
            lines.insert(i, lines[i])
        elif kind == "unknown":
            lines.insert(i, "surprise = 1")
        elif kind == "truncate":
            lines = lines[:i]
    text = "\n".join(lines) + "\n"
    encoding = draw(st.sampled_from(["utf-8"] * 6 + ["utf-16", "latin-1", "garbage", "empty"]))
    if encoding == "empty":
        data = b""
    elif encoding == "garbage":
        data = text.encode() + bytes([0xFF, 0xFE, 0x80])
    elif encoding == "latin-1":
        data = (text + 'description = "é"\n').encode("latin-1")
    else:
        data = text.encode(encoding)
    return draw(st.sampled_from(["broken.toml", "my scenario.toml", "x.toml"])), data


HUGE_VALUES = ["1e200", "1e300", "1.7e308", "1e-300"]
#: lines holding one number (``key = 1.5``)
_NUMERIC = [
    i
    for i, line in enumerate(_LINES)
    if "=" in line and line.split("=", 1)[1].strip().lstrip("-").replace(".", "", 1).isdigit()
]


def check_scenario_file(name: str, data: bytes) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / name
        path.write_bytes(data)
        try:
            load_scenario(path)
        except FormationError as exc:
            assert str(exc).startswith(f"{name}: "), str(exc)
            return
        try:
            env = fm.parallel_env(scenario=os.fspath(path), max_cycles=2)
        except FormationError as exc:
            _names_one_of(exc, [name, "scenario", "argument"])
            return
        try:
            _run(env)
        except FormationError as exc:
            _names_one_of(exc, [name, "scenario", "argument"])


@FAST
@given(broken_scenarios())
def test_broken_scenario_files_give_an_error_naming_the_file_or_a_finite_run(case):
    check_scenario_file(*case)


# ---------------------------------------------------------------------- huge values, seeds
# Cases that once failed: a huge-but-finite argument overflowed the state (FloatingPointError)
# or a default (np.arange over duration / dt), a seed such as -1 or 1.5 raised numpy's own
# ValueError/TypeError, num_formations NaN or None a bare ValueError/TypeError, and
# gap_width/start_spread were silently ignored with task='track'.
HUGE_ARGUMENTS = [
    "follower_gain",
    "dt",
    "max_leader_speed",
    "max_follower_speed",
    "max_scale_rate",
    "max_rotation_rate",
    "max_shape_rate",
    "initial_noise",
    "observation_noise",
    "safety_radius",
    "gap_width",
    "start_spread",
    "reward_weights",
]


@PENDING
@given(st.sampled_from(BASES), st.sampled_from(HUGE_ARGUMENTS), st.sampled_from(HUGE))
def test_huge_arguments_give_a_clear_error_or_a_finite_run(base, name, value):
    kw = {**base, name: value, "max_cycles": 3}
    if name == "reward_weights":
        kw[name] = {"collision": value}
    if ignored_with_track(kw):
        kw["task"] = "passage"
    assert any(has_huge(v) for v in kw.values())
    check_config(kw)


@PENDING
@given(PENDING_SEEDS)
def test_invalid_seeds_give_an_error_naming_the_seed(seed):
    env = fm.parallel_env(max_cycles=3)
    with pytest.raises(FormationError, match="seed"):
        env.reset(seed=seed)


@pytest.mark.parametrize("num_formations", [NAN, None, INF])
def test_num_formations_nan_or_none_gives_a_config_error(num_formations):
    with pytest.raises(FormationError, match="num_formations"):
        make_sb3_vec_env("leader", num_formations, max_cycles=3)


@PENDING
@given(
    st.one_of(
        st.fixed_dictionaries({"gap_width": st.floats(0.5, 5.0)}),
        st.fixed_dictionaries({"start_spread": st.floats(0.0, 3.0)}),
        st.fixed_dictionaries(
            {"gap_width": st.floats(0.5, 5.0), "start_spread": st.floats(0.0, 3.0)}
        ),
    )
)
def test_passage_arguments_with_task_track_are_refused(kw):
    assert ignored_with_track({"task": "track", **kw})
    with pytest.raises(FormationError, match="gap_width|start_spread"):
        fm.parallel_env(task="track", max_cycles=3, **kw)


@PENDING
@given(broken_scenarios(huge=True))
def test_huge_scenario_values_give_an_error_naming_the_file_or_a_finite_run(case):
    check_scenario_file(*case)


def test_valid_num_formations_still_build():
    for nf in (1, 2, 2.0, np.int64(2)):
        venv = make_sb3_vec_env("leader", nf, seed=0, max_cycles=3)
        venv.reset()
        venv.step(np.zeros((venv.num_envs, 2)))
    for nf in (0, -1, 1.5, "2", True):
        with pytest.raises(FormationError, match="num_formations"):
            make_sb3_vec_env("leader", nf, max_cycles=3)
