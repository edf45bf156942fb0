"""The B = 1 fast path of the PettingZoo env and the engine: same numbers as the general path.

The fast path (one action block, joint reward arrays, the fused track norm, the small-pair
distances) must give exactly what the kind-by-kind path gives, keep every action error, and
the bench's minimal ParallelEnv bound must compute what the env computes.
"""

import numpy as np
import pytest

from cplx_marl.envs import formation_maneuver_v0 as fm
from cplx_marl.envs.batched import FormationBatch, JointActions
from cplx_marl.envs.config import FormationManeuverConfig
from cplx_marl.envs.formation_maneuver import ActionError, FormationManeuverEnv
from cplx_marl.training.bench_bound import MinimalTrackEnv

CONFIGS = [
    dict(followers="agents"),
    dict(),
    dict(task="passage", followers="agents"),
    dict(scenario="paper_3d", followers="agents"),
    dict(followers="agents", substeps=2, terminate_on_collision=True, safety_radius=0.6),
    dict(leader_action="maneuver", followers="agents"),
]


class _SlowBatch(FormationBatch):
    """The engine through its general paths: a diagnostics() override turns the fused track
    norm off, a _score override turns the env's joint-array path off."""

    def diagnostics(self):
        return super().diagnostics()

    def _score(self, acts):
        return super()._score(dict(acts))  # a plain dict: the kind-by-kind reward terms


class _SlowEnv(FormationManeuverEnv):
    def _make_engine(self, resolved):
        return _SlowBatch(resolved, 1)


def _actions(env, rng, scale=1.5):
    return {
        a: rng.uniform(-scale, scale, env.action_space(a).shape).astype(np.float32)
        for a in env.agents
    }


def _assert_same(a, b):
    """Equal bit for bit, with the same types and key order."""
    if isinstance(a, dict):
        assert list(a) == list(b)
        for k in a:
            _assert_same(a[k], b[k])
    elif isinstance(a, (tuple, list)):
        assert len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            _assert_same(x, y)
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape
        np.testing.assert_array_equal(a, b)
    else:
        assert type(a) is type(b) and a == b


@pytest.mark.parametrize("kw", CONFIGS, ids=lambda kw: ",".join(f"{k}={v}" for k, v in kw.items()))
def test_fast_path_equals_general_path_bit_for_bit(kw):
    fast, slow = fm.parallel_env(**kw), _SlowEnv(**kw)
    _assert_same(fast.reset(seed=3), slow.reset(seed=3))
    rng = np.random.default_rng(0)
    for _ in range(60):
        act = _actions(fast, rng)
        _assert_same(fast.step(act), slow.step(dict(act)))
        _assert_same(fast.state(), slow.state())
        if not fast.agents:
            _assert_same(fast.reset(), slow.reset())


def test_engine_joint_actions_equal_plain_dict_and_leave_callers_arrays_alone():
    cfg = FormationManeuverConfig.from_kwargs(followers="agents")
    a, b = FormationBatch(cfg, 3), FormationBatch(cfg, 3)
    a.reset(None, [1, 2, 3])
    b.reset(None, [1, 2, 3])
    rng = np.random.default_rng(1)
    for _ in range(5):
        block = rng.uniform(-2, 2, (3, 6, 2))
        plain = {"leader": block[:, :3].copy(), "follower": block[:, 3:].copy()}
        before = {k: v.copy() for k, v in plain.items()}
        joint = JointActions(leader=block[:, :3], follower=block[:, 3:])
        joint.joint = block
        ra, rb = a.step(plain), b.step(joint)
        for k in plain:  # the engine clips a copy of a plain dict's arrays
            np.testing.assert_array_equal(plain[k], before[k])
        assert block.max() <= 1.0 and block.min() >= -1.0  # a JointActions block is clipped
        for x, y in zip(
            (ra.rewards, ra.terms, ra.terminated, ra.truncated, ra.t, ra.collision),
            (rb.rewards, rb.terms, rb.terminated, rb.truncated, rb.t, rb.collision),
            strict=True,
        ):
            _assert_same(x, y)
        _assert_same(a.observe(), b.observe())


def test_bound_computes_what_the_env_computes():
    env, bound = fm.parallel_env(followers="agents"), MinimalTrackEnv()
    assert bound.possible_agents == env.possible_agents
    for a in env.possible_agents:
        assert bound.observation_space(a) == env.observation_space(a)
        assert bound.action_space(a) == env.action_space(a)
    ours, theirs = env.reset(seed=4), bound.reset(seed=4)
    rng = np.random.default_rng(2)
    steps = 0
    for _ in range(2 * env.max_cycles + 5):
        act = _actions(env, rng, 1.3)
        out_a, out_b = env.step(act), bound.step(act)
        for x, y in zip(out_a, out_b, strict=True):
            assert list(x) == list(y)
            for agent in x:
                if isinstance(x[agent], dict):
                    assert list(x[agent]) == list(y[agent])
                    np.testing.assert_allclose(
                        list(x[agent].values()), list(y[agent].values()), rtol=1e-12, atol=1e-12
                    )
                else:
                    np.testing.assert_allclose(x[agent], y[agent], rtol=1e-6, atol=1e-6)
        steps += 1
        if not env.agents:
            assert not bound.agents and steps == env.max_cycles
            steps = 0
            env.reset()
            bound.reset()
    del ours, theirs


def _step_with(env, agent, action):
    act = {a: np.zeros(env.action_space(a).shape, np.float32) for a in env.agents}
    act[agent] = action
    return env.step(act)


@pytest.mark.parametrize(
    "action, message",
    [
        (np.array([True, False]), "not numeric"),
        (np.array([1 + 1j, 0]), "is complex"),
        (np.zeros(3, np.float32), r"has shape \(3,\), expected \(2,\)"),
        (np.array([np.nan, 0.0], np.float32), "not finite"),
        (np.array([np.inf, 0.0]), "not finite"),
        (np.array(["a", "b"]), "not numeric"),
        (np.zeros((1, 2)), r"has shape \(1, 2\)"),
    ],
)
def test_bad_actions_raise_the_same_clear_errors(action, message):
    env = fm.parallel_env(followers="agents")
    env.reset(seed=0)
    with pytest.raises(ActionError, match=rf"agent 'follower_1'.*{message}|{message}"):
        _step_with(env, "follower_1", action)


def test_missing_and_extra_agents_are_named():
    env = fm.parallel_env(followers="agents")
    env.reset(seed=0)
    act = {a: np.zeros(2, np.float32) for a in env.agents}
    del act["leader_2"]
    with pytest.raises(ActionError, match="missing action for live agent 'leader_2'"):
        env.step(act)
    act["leader_2"], act["leader_9"] = np.zeros(2), np.zeros(2)
    with pytest.raises(ActionError, match="unknown agent 'leader_9'"):
        env.step(act)


def test_lists_ints_and_float64_give_what_float32_gives():
    envs = [fm.parallel_env(followers="agents") for _ in range(4)]
    for e in envs:
        e.reset(seed=1)
    rng = np.random.default_rng(3)
    for _ in range(5):
        base = {a: np.round(rng.uniform(-1, 1, 2), 0).astype(np.float32) for a in envs[0].agents}
        forms = [
            base,
            {a: v.astype(np.float64) for a, v in base.items()},
            {a: v.astype(np.int64) for a, v in base.items()},
            {a: v.tolist() for a, v in base.items()},
        ]
        outs = [e.step(f) for e, f in zip(envs, forms, strict=True)]
        for o in outs[1:]:
            _assert_same(outs[0], o)


def test_huge_finite_actions_are_clipped_not_refused():
    env = fm.parallel_env(followers="agents")
    env.reset(seed=0)
    act = {a: np.full(2, 1e308) for a in env.agents}  # their sum overflows to inf
    env.step(act)
    assert np.all(np.isfinite(env.x))


def test_max_cycles_setter_reaches_the_step():
    env = fm.parallel_env(followers="agents")
    env.reset(seed=0)
    env.step({a: np.zeros(2, np.float32) for a in env.agents})
    env.max_cycles = 3
    for _ in range(2):
        *_, truncations, _ = env.step({a: np.zeros(2, np.float32) for a in env.agents})
    assert all(truncations.values()) and env.agents == []
