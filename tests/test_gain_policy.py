"""The structured follower policy (training.gain_policy): eq. (ff1)'s terms with learned gains."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
torch = pytest.importorskip("torch")

from stable_baselines3 import PPO  # noqa: E402

from cplx_marl.baselines.evaluate import make_baseline_policies  # noqa: E402
from cplx_marl.envs import formation_maneuver_v0  # noqa: E402
from cplx_marl.envs.follower_general import GeneralFollowerObservation  # noqa: E402
from cplx_marl.sampler import RandomSpec, sample_scenario  # noqa: E402
from cplx_marl.training.config import TrainConfig, TrainConfigError  # noqa: E402
from cplx_marl.training.gain_policy import FF1GainPolicy, GainExtractor, ff1_gains  # noqa: E402
from cplx_marl.training.train import main  # noqa: E402

torch.set_num_threads(1)

ENV = {"dt": 0.05, "observation_layout": "general", "max_readers": 8, "max_cycles": 20}


def _obs_rows(n: int, seed: int, rot: complex = 1.0) -> np.ndarray:
    """General observations of a perturbed random formation, rotated by ``rot``."""
    F = sample_scenario(RandomSpec(n_range=(n, n)), seed).scenario.formation
    rng = np.random.default_rng(seed)
    p = (F.r + 0.3 * (rng.normal(size=F.n) + 1j * rng.normal(size=F.n))) * rot
    v = (rng.normal(size=F.n) + 1j * rng.normal(size=F.n)) * rot
    o = GeneralFollowerObservation(F, max_readers=8)

    def world(z):
        return np.stack([z.real, z.imag], axis=-1)[None]

    return o(world(p), world(v))[0]


def _extractor(seed: int = 0) -> GainExtractor:
    torch.manual_seed(seed)
    ex = GainExtractor(16 + 3 * 8, [16], g0=(0.3, 0.6), feature_scale=10.0)
    for prm in ex.gain_net.parameters():  # a non-trivial learned correction
        torch.nn.init.normal_(prm, std=0.5)
    return ex


def test_action_rotates_with_the_formation_and_vanishes_at_the_targets() -> None:
    ex = _extractor()
    rot = np.exp(0.7j)
    a = ex.forward_actor(torch.as_tensor(_obs_rows(12, 3))).detach().numpy()
    b = ex.forward_actor(torch.as_tensor(_obs_rows(12, 3, rot))).detach().numpy()
    za, zb = a[:, 0] + 1j * a[:, 1], b[:, 0] + 1j * b[:, 1]
    np.testing.assert_allclose(zb, rot * za, atol=1e-5)
    assert np.abs(za).max() > 1e-2  # the check is not on zeros
    # every follower at its target, everything at rest: both terms are 0, so is the action
    F = sample_scenario(RandomSpec(n_range=(12, 12)), 3).scenario.formation
    zero = GeneralFollowerObservation(F, max_readers=8)(
        np.stack([F.r.real, F.r.imag], -1)[None], np.zeros((1, F.n, 2))
    )[0]
    out = ex.forward_actor(torch.as_tensor(zero)).detach().numpy()
    assert np.abs(out).max() < 1e-6


def _one_update(tmp_path, name: str, **kw) -> TrainConfig:
    """A PPO run of the ff1_gains policy that makes one update (64 steps, one env)."""
    base = dict(
        task="track",
        group="follower",
        total_timesteps=64,
        num_envs=1,
        n_steps=64,
        batch_size=64,
        n_epochs=1,
        eval_freq=0,
        checkpoint_freq=0,
        progress_bar=False,
        output_dir=str(tmp_path),
        run_name=name,
        env=dict(ENV),
        policy_arch="ff1_gains",
        normalize_obs=False,
    )
    return TrainConfig(**{**base, **kw})


def test_ff1_initialised_policy_is_the_per_agent_law(tmp_path) -> None:
    """gain_init='ff1': before any update, the deterministic action is FollowerFF1Policy's."""
    # one update at a learning rate that moves nothing measurable
    res = main(_one_update(tmp_path, "g", gain_init="ff1", learning_rate=1e-12))
    model = PPO.load(res.model_path, device="cpu")
    assert isinstance(model.policy, FF1GainPolicy)
    env = formation_maneuver_v0.parallel_env(
        task="track", leaders="scripted", followers="agents", **ENV
    )
    obs, _ = env.reset(seed=4)
    for _ in range(5):  # states off the targets, with neighbour velocities
        obs, *_ = env.step({a: env.action_space(a).sample() * 0.3 for a in env.agents})
    base = make_baseline_policies(env, follower_law="ff1")
    agents = [a for a in env.agents if a.startswith("follower")]
    rows = np.stack([obs[a] for a in agents])
    want = np.stack([base[a].predict(obs[a])[0] for a in agents])
    got = model.predict(rows, deterministic=True)[0]
    np.testing.assert_allclose(got, want, atol=2e-5)
    assert np.abs(want).max() > 1e-2
    rc = env.unwrapped.resolved
    g_v, g_p = ff1_gains(rc.scenario.alpha_1, rc.dt, rc.max_follower_speed, rc.length_scale)
    np.testing.assert_allclose(model.policy.mlp_extractor.g0.detach().numpy()[[0, 2]], [g_v, g_p])


@pytest.mark.parametrize(
    "kw, words",
    [
        ({"policy_arch": "gnn"}, "TrainConfig.policy_arch: must be one of"),
        ({"policy_arch": "ff1_gains", "gain_init": "one"}, "TrainConfig.gain_init: must be one"),
        ({"policy_arch": "ff1_gains", "normalize_obs": False}, "it needs env observation_layout"),
        ({"policy_arch": "ff1_gains", "env": {"observation_layout": "general"}}, "normalize_obs"),
        ({"policy_arch": "ff1_gains", "group": "leader", "normalize_obs": False}, "follower"),
        ({"log_std_init": float("nan")}, "TrainConfig.log_std_init: must be a number"),
    ],
)
def test_bad_policy_arch_settings_name_the_field(kw, words) -> None:
    base = {"task": "track", "group": "follower", **kw}
    if base.get("policy_arch") == "ff1_gains" and "env" not in kw and "layout" not in words:
        base["env"] = {"observation_layout": "general"}
    with pytest.raises(TrainConfigError, match=words):
        TrainConfig(**base)


def _sensed_rows(n: int, seed: int, rot: complex = 1.0, v_scale: float = 1.0) -> np.ndarray:
    """General observations with the sensing block (4 slots, a wide radius so slots fill)."""
    from cplx_marl.envs.follower_general import FollowerSensing

    F = sample_scenario(RandomSpec(n_range=(n, n)), seed).scenario.formation
    rng = np.random.default_rng(seed)
    p = (F.r + 0.3 * (rng.normal(size=F.n) + 1j * rng.normal(size=F.n))) * rot
    v = v_scale * (rng.normal(size=F.n) + 1j * rng.normal(size=F.n)) * rot
    sensing = FollowerSensing(k=4, radius=3.0, safety_radius=0.25, dt=0.05, max_speed=20.0)
    o = GeneralFollowerObservation(F, max_readers=8, sensing=sensing)

    def world(z):
        return np.stack([z.real, z.imag], axis=-1)[None]

    return o(world(p), world(v))[0]


def test_avoidance_term_rotates_with_the_formation_and_acts_only_on_approach() -> None:
    rows = _sensed_rows(20, 5)
    ex = GainExtractor(rows.shape[1], [16], g0=(0.3, 0.6), feature_scale=10.0, sensing=4)
    # at initialisation the avoidance head is 0: the action is the law without sensing
    base = GainExtractor(16 + 3 * 8, [16], g0=(0.3, 0.6), feature_scale=10.0)
    with torch.no_grad():
        base.g0.copy_(ex.g0)
        base.gain_net.load_state_dict(ex.gain_net.state_dict())
        np.testing.assert_allclose(
            ex.forward_actor(torch.as_tensor(rows)).numpy(),
            base.forward_actor(torch.as_tensor(rows[:, : 16 + 3 * 8])).numpy(),
            atol=1e-7,
        )
        for prm in ex.avoid_net.parameters():
            torch.nn.init.normal_(prm, std=0.5)
    rot = np.exp(-1.1j)
    a = ex.avoidance(torch.as_tensor(rows)).detach().numpy()
    b = ex.avoidance(torch.as_tensor(_sensed_rows(20, 5, rot))).detach().numpy()
    za, zb = a[:, 0] + 1j * a[:, 1], b[:, 0] + 1j * b[:, 1]
    assert np.abs(za).max() > 1e-3  # some follower is approached: not a check on zeros
    np.testing.assert_allclose(zb, rot * za, atol=1e-5)
    # with every agent at rest nobody approaches anyone: the term is exactly 0
    still = ex.avoidance(torch.as_tensor(_sensed_rows(20, 5, v_scale=0.0))).detach().numpy()
    assert np.abs(still).max() == 0.0


def test_saturated_position_term_is_linear_near_the_targets_and_bounded_far_away() -> None:
    """gain_saturation: g_p z_p / (1 + |z_p| / z_s). Small residuals see the linear law (so
    the steady state and the fixed point are the linear one's), large ones at most |g_p| z_s,
    and the action still rotates with the formation."""
    g0 = (0.0, 2.0)  # position term only, so the action is that term
    lin = GainExtractor(16 + 3 * 8, [16], g0=g0, feature_scale=10.0)
    sat = GainExtractor(16 + 3 * 8, [16], g0=g0, feature_scale=10.0, saturation=0.01)
    rows = torch.as_tensor(_obs_rows(12, 3))
    zp = rows[:, 12].numpy() + 1j * rows[:, 13].numpy()
    a_lin = lin.forward_actor(rows).detach().numpy()
    a_sat = sat.forward_actor(rows).detach().numpy()
    za, zs = a_lin[:, 0] + 1j * a_lin[:, 1], a_sat[:, 0] + 1j * a_sat[:, 1]
    np.testing.assert_allclose(zs, za / (1 + np.abs(zp) / 0.01), rtol=1e-4)
    assert np.abs(zs).max() <= 2.0 * 0.01 + 1e-7  # |g_p| z_s
    assert np.abs(zp).max() > 0.05  # far from the targets: the bound is the one acting
    small = rows.clone()
    small[:, 12:14] *= 1e-4  # residuals far below z_s
    a_small = sat.forward_actor(small).detach().numpy()
    np.testing.assert_allclose(a_small, 1e-4 * a_lin, rtol=2e-2, atol=1e-9)
    rot = np.exp(0.7j)
    b = sat.forward_actor(torch.as_tensor(_obs_rows(12, 3, rot))).detach().numpy()
    np.testing.assert_allclose(b[:, 0] + 1j * b[:, 1], rot * zs, atol=1e-6)


def test_gain_saturation_is_saved_with_the_policy_and_checked(tmp_path) -> None:
    res = main(_one_update(tmp_path, "sat", gain_saturation=0.02))
    ex = PPO.load(res.model_path, device="cpu").policy.mlp_extractor
    assert ex.log_zsat is not None
    # PPO moves it a little from its start
    assert float(torch.exp(ex.log_zsat.detach())) == pytest.approx(0.02, rel=0.2)
    for bad, words in (
        (0.0, "TrainConfig.gain_saturation: must be None or a number"),
        (True, "TrainConfig.gain_saturation: must be None or a number"),
    ):
        with pytest.raises(TrainConfigError, match=words):
            TrainConfig(
                task="track",
                group="follower",
                policy_arch="ff1_gains",
                normalize_obs=False,
                gain_saturation=bad,
                env={"observation_layout": "general"},
            )
    with pytest.raises(TrainConfigError, match="gain_saturation: saturates policy_arch"):
        TrainConfig(task="track", group="follower", gain_saturation=0.01)
