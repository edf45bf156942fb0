"""TorchRL: the native batched env (``make_torchrl_env(..., num_envs=B)``) over the engine.

Needs the ``[torchrl]`` extra; the main venv skips this module.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torchrl", reason="needs the [torchrl] extra (pip install torchrl)")

import torch  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

from cplx_marl.envs import formation_maneuver_v0  # noqa: E402
from cplx_marl.envs.config import ConfigError  # noqa: E402
from cplx_marl.envs.torchrl import make_torchrl_env  # noqa: E402
from cplx_marl.envs.torchrl_batched import FormationTorchRLEnv  # noqa: E402

VARIANTS = {
    "track": dict(task="track", followers="agents"),
    "passage": dict(task="passage", followers="agents"),
    "commander": dict(task="passage", leader_action="maneuver"),
    "leader_follower": dict(
        group_map="leader_follower", task="passage", leader_action="maneuver", followers="agents"
    ),
}


def _leaves(spec):
    return {
        k: (tuple(spec[k].shape), spec[k].dtype, type(spec[k]).__name__)
        for k in spec.keys(True, True)
    }


@pytest.mark.parametrize("name", list(VARIANTS))
def test_specs_pass_check_env_specs_and_match_the_serial_wrapper(name):
    kw = VARIANTS[name]
    B = 64 if name == "track" else 8
    env = make_torchrl_env(num_envs=B, seed=0, **kw)
    assert isinstance(env, FormationTorchRLEnv)
    assert env.batch_size == (B,)
    check_env_specs(env, seed=0)
    serial = make_torchrl_env(seed=0, **kw)
    assert env.group_map == serial.group_map
    for attr in ("observation_spec", "full_action_spec", "full_reward_spec", "full_done_spec"):
        ours, theirs = _leaves(getattr(env, attr)), _leaves(getattr(serial, attr))
        assert list(ours) == list(theirs), attr
        for key, (shape, dtype, cls) in theirs.items():
            assert ours[key] == ((B, *shape), dtype, cls), (attr, key)
    low = env.full_action_spec[next(iter(env.group_map)), "action"].space.low
    assert (low == -1).all()


def _replay(kw, seed, B, steps, max_cycles=None):
    """Rollout of the batched env with random actions; each formation replayed in PettingZoo."""
    if max_cycles is not None:
        kw = dict(kw, max_cycles=max_cycles)
    env = make_torchrl_env(num_envs=B, seed=seed, **kw)
    torch.manual_seed(0)
    td = env.rollout(steps, break_when_any_done=False)
    env_kw = {k: v for k, v in kw.items() if k != "group_map"}
    for b in range(B):
        pz = formation_maneuver_v0.parallel_env(**env_kw)
        obs, _ = pz.reset(seed=seed + b)
        for t in range(steps):
            row = td[b, t]
            for g, names in env.group_map.items():
                for i, a in enumerate(names):
                    np.testing.assert_allclose(
                        row[g, "observation"][i].numpy(),
                        obs[a],
                        rtol=1e-5,
                        atol=1e-5,
                        err_msg=f"{b} {t} {a}",
                    )
            np.testing.assert_allclose(row["state"].numpy(), pz.state(), rtol=1e-5, atol=1e-5)
            actions = {
                a: row[g, "action"][i].numpy()
                for g, names in env.group_map.items()
                for i, a in enumerate(names)
            }
            obs, rew, term, trunc, infos = pz.step(actions)
            nxt = row["next"]
            for g, names in env.group_map.items():
                for i, a in enumerate(names):
                    np.testing.assert_allclose(
                        nxt[g, "reward"][i, 0].item(), rew[a], rtol=1e-5, atol=1e-5
                    )
                    assert bool(nxt[g, "terminated"][i, 0]) == term[a]
                    assert bool(nxt[g, "truncated"][i, 0]) == trunc[a]
                    np.testing.assert_allclose(
                        nxt[g, "info", "t"][i].item(), infos[a]["t"], rtol=1e-6
                    )
                    np.testing.assert_allclose(
                        nxt[g, "observation"][i].numpy(), obs[a], rtol=1e-5, atol=1e-5
                    )
            assert bool(nxt["done"][0]) == (any(term.values()) or any(trunc.values()))
            if not pz.agents:
                obs, _ = pz.reset()  # continues formation b's generator, as the env does
    return td


@pytest.mark.parametrize("name", ["track", "commander", "leader_follower"])
def test_each_formation_equals_the_pettingzoo_env(name):
    _replay(VARIANTS[name], seed=7, B=3, steps=30)


def test_formations_equal_pettingzoo_across_resets_with_observation_noise():
    kw = dict(task="track", followers="agents", observation_noise=0.01)
    td = _replay(kw, seed=3, B=2, steps=50, max_cycles=20)
    done = td["next", "done"][0, :, 0].numpy()
    assert np.flatnonzero(done).tolist() == [19, 39]


def test_partial_reset_resets_only_masked_formations():
    env = make_torchrl_env(task="track", followers="agents", num_envs=4, seed=0)
    td = env.reset()
    for _ in range(5):
        td = env.rand_step(td)
        td = td["next"]
    before = td.clone()
    state = env.engine.x.copy()
    td["_reset"] = torch.tensor([[True], [False], [True], [False]])
    out = env.reset(td)
    assert env.engine.steps.tolist() == [0, 5, 0, 5]
    np.testing.assert_array_equal(env.engine.x[[1, 3]], state[[1, 3]])
    for b in (1, 3):
        torch.testing.assert_close(
            out["leader", "observation"][b], before["leader", "observation"][b]
        )
        torch.testing.assert_close(out["state"][b], before["state"][b])
    t = out["leader", "info", "t"][:, 0].tolist()
    assert t[0] == 0 and t[2] == 0 and t[1] > 0 and t[3] > 0
    fresh = make_torchrl_env(task="track", followers="agents", num_envs=4, seed=0).reset()
    # formations 0 and 2 continue their generators: a new episode, not the seeded one
    assert not torch.equal(out["follower", "observation"][0], fresh["follower", "observation"][0])
    out["_reset"] = torch.zeros(4, 1, dtype=torch.bool)
    env.reset(out)  # an empty mask resets nothing
    assert env.engine.steps.tolist() == [0, 5, 0, 5]


def test_group_reset_mask_resets_its_formation():
    env = make_torchrl_env(task="track", followers="agents", num_envs=3, seed=0)
    td = env.reset()
    td = env.rand_step(td)["next"]
    td["leader", "_reset"] = torch.tensor([[[False]] * 3, [[True]] * 3, [[False]] * 3])
    env.reset(td)
    assert env.engine.steps.tolist() == [1, 0, 1]


def test_rollout_of_300_steps_resets_done_formations():
    env = make_torchrl_env(task="passage", followers="agents", num_envs=16, max_cycles=40, seed=0)
    td = env.rollout(300, break_when_any_done=False)
    assert td.batch_size == (16, 300)
    assert td["next", "follower", "reward"].shape == (16, 300, 3, 1)
    done = td["next", "done"][..., 0]
    assert done.sum(1).min() >= 300 // 40
    t = td["next", "leader", "info", "t"][..., 0]
    assert (t[done] <= 40 * env.engine.dt + 1e-4).all()
    after = td["leader", "info", "t"][:, 1:][done[:, :-1]]  # the root after a done is a reset
    assert (after == 0).all()
    assert torch.isfinite(td["next", "leader", "reward"]).all()


def test_same_seed_same_rollout_and_seed_offsets():
    a = make_torchrl_env(task="track", followers="agents", num_envs=3, seed=5).reset()
    b = make_torchrl_env(task="track", followers="agents", num_envs=3, seed=5).reset()
    c = make_torchrl_env(task="track", followers="agents", num_envs=1, seed=6).reset()
    torch.testing.assert_close(a["follower", "observation"], b["follower", "observation"])
    torch.testing.assert_close(a["follower", "observation"][1], c["follower", "observation"][0])


def test_device_and_explicit_group_map():
    groups = {"west": ["leader_0", "leader_1"], "east": ["leader_2"]}
    env = make_torchrl_env(group_map=groups, task="track", num_envs=2, device="cpu", seed=0)
    assert env.group_map == groups
    td = env.rollout(3)
    assert td.device == torch.device("cpu")
    assert td["west", "observation"].shape == (2, 3, 2, 9)
    no_state = make_torchrl_env(task="track", num_envs=2, return_state=False, seed=0)
    assert "state" not in no_state.observation_spec.keys()
    check_env_specs(no_state, seed=0)
    with pytest.raises(ConfigError, match="mixes agent kinds"):
        make_torchrl_env(
            group_map={
                "all": [
                    "leader_0",
                    "leader_1",
                    "leader_2",
                    "follower_0",
                    "follower_1",
                    "follower_2",
                ]
            },
            task="track",
            followers="agents",
            num_envs=2,
        )
    with pytest.raises(ConfigError, match="leaves out"):
        make_torchrl_env(group_map={"west": ["leader_0"]}, task="track", num_envs=2)
    with pytest.raises(ValueError, match="group_map must be one of"):
        make_torchrl_env(group_map="per_agent", task="track", num_envs=2)


@pytest.mark.parametrize("bad", [0, -1, 2.5, "x", True])
def test_bad_num_envs_names_the_argument(bad):
    with pytest.raises(ValueError, match="num_envs"):
        make_torchrl_env(task="track", num_envs=bad)


def test_non_finite_action_is_rejected():
    env = make_torchrl_env(task="track", num_envs=2, seed=0)
    td = env.reset()
    td["leader", "action"] = torch.zeros(2, 3, 2)
    td["leader", "action"][1, 2, 0] = float("nan")
    with pytest.raises(ValueError, match="formation 1, agent 'leader_2'"):
        env.step(td)


def test_collector_with_reward_sum_resets_done_formations():
    try:
        from torchrl.collectors import Collector
    except ImportError:  # torchrl < 0.12
        from torchrl.collectors import SyncDataCollector as Collector
    from torchrl.envs import RewardSum, TransformedEnv

    base = make_torchrl_env(task="passage", followers="agents", num_envs=4, max_cycles=15, seed=0)
    env = TransformedEnv(
        base,
        RewardSum(in_keys=base.reward_keys, reset_keys=[(g, "_reset") for g in base.group_map]),
    )
    col = Collector(env, None, frames_per_batch=4 * 20, total_frames=4 * 40)
    try:
        batches = [b.clone() for b in col]
    finally:
        col.shutdown()
    data = torch.cat(batches, dim=1)  # (4, 40): each formation's 40 steps in order
    done = data["next", "done"][..., 0]
    assert done.sum(1).tolist() == [2, 2, 2, 2]  # 15 and 30 steps (nothing ends a passage early)
    t = data["next", "leader", "info", "t"][..., 0]
    dt = base.engine.dt
    torch.testing.assert_close(t[:, 15], torch.full((4,), dt))  # first step of episode 2
    ret = data["next", "leader", "episode_reward"][:, 14, :, 0]
    torch.testing.assert_close(ret, data["next", "leader", "reward"][:, :15, :, 0].sum(1))
