"""CMA-ES on the follower law's gains (training.es, ``cplx-marl train --algo es``)."""

from __future__ import annotations

import csv

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("cma")
torch = pytest.importorskip("torch")

from cplx_marl.training.config import TrainConfig, TrainConfigError  # noqa: E402
from cplx_marl.training.es import train_seed  # noqa: E402
from cplx_marl.training.evaluate import evaluate_many  # noqa: E402
from cplx_marl.training.train import main  # noqa: E402

ENV = {
    "dt": 0.05,
    "scenario": "paper_2d",
    "observation_layout": "general",
    "max_readers": 8,
    "max_cycles": 30,
    "reward_weights": {"tracking": 1, "residual": 0},
}


def _cfg(tmp_path, name: str, **kw) -> TrainConfig:
    base = dict(
        task="track",
        group="follower",
        algo="es",
        policy_arch="ff1_gains",
        normalize_obs=False,
        total_timesteps=3000,
        es_popsize=4,
        es_episodes=2,
        eval_freq=1000,
        eval_episodes=2,
        checkpoint_freq=0,
        progress_bar=False,
        output_dir=str(tmp_path),
        run_name=name,
        env=dict(ENV),
    )
    return TrainConfig(**{**base, **kw})


def _generations(path) -> list[dict]:
    with open(path) as fh:
        return list(csv.DictReader(fh))


def test_es_run_saves_loads_and_improves_on_zero_gains(tmp_path) -> None:
    res = main(_cfg(tmp_path, "es", total_timesteps=6000))
    rows = _generations(tmp_path / "es" / "es.csv")
    assert len(rows) >= 3 and int(rows[-1]["timesteps"]) == res.num_timesteps >= 6000
    assert (tmp_path / "es" / "best_model.zip").is_file()
    # the model file holds the CMA mean of the last generation
    from stable_baselines3 import PPO

    model = PPO.load(res.model_path, device="cpu")
    g0 = model.policy.mlp_extractor.g0.detach().numpy().copy()
    last = [float(rows[-1][k]) for k in ("g_v_re", "g_v_im", "g_p_re", "g_p_im")]
    np.testing.assert_allclose(g0, last, rtol=1e-6)
    # it loads as any run, and on seeds no generation saw (training seeds are >= 10**7) its
    # error is below the zero law's it started from
    table = evaluate_many([str(tmp_path / "es")], episodes=3, seed=0, best=False)
    learned = table[str(tmp_path / "es")]["tracking_error_mean"]
    from cplx_marl.training.evaluate import make_env, run_episodes

    tap = make_env({"task": "track", "leaders": "scripted", "followers": "agents", **ENV})
    with torch.no_grad():
        model.policy.mlp_extractor.g0.zero_()
    agents = [a for a in tap.possible_agents if a.startswith("follower")]
    eps = run_episodes(tap, dict.fromkeys(agents, model), range(3))
    zero = float(np.mean([e.error.mean() for e in eps]))
    assert float(np.abs(g0).max()) > 0.05
    assert learned < 0.8 * zero


def test_es_is_deterministic_for_a_seed(tmp_path) -> None:
    a = main(_cfg(tmp_path, "a", eval_freq=0))
    b = main(_cfg(tmp_path, "b", eval_freq=0))
    ra, rb = _generations(tmp_path / "a" / "es.csv"), _generations(tmp_path / "b" / "es.csv")
    for x, y in zip(ra, rb, strict=True):
        assert {k: v for k, v in x.items() if k != "wall_time"} == {
            k: v for k, v in y.items() if k != "wall_time"
        }
    assert a.num_timesteps == b.num_timesteps


def test_training_seeds_are_disjoint_from_evaluation_seeds() -> None:
    seeds = train_seed(0, 0, 8) + train_seed(2, 999, 8)
    assert min(seeds) >= 10**7 and len(set(seeds)) == len(seeds)
    assert not set(train_seed(0, 1, 8)) & set(train_seed(1, 0, 8))


@pytest.mark.parametrize(
    "kw, words",
    [
        ({"policy_arch": "mlp", "normalize_obs": True}, "TrainConfig.algo: 'es' searches"),
        ({"es_popsize": 1}, "TrainConfig.es_popsize: must be an integer in"),
        ({"es_episodes": 0}, "TrainConfig.es_episodes"),
        ({"es_sigma": 0.0}, "TrainConfig.es_sigma"),
        ({"es_sigma": float("inf")}, "TrainConfig.es_sigma"),
        ({"es_search": "velocity"}, "TrainConfig.es_search: must be one of 'all', 'position'"),
        ({"es_search": "position"}, "TrainConfig.es_search: 'position' holds the velocity"),
        ({"es_collision_penalty": -1.0}, "TrainConfig.es_collision_penalty: must be a number"),
        ({"es_collision_penalty": "big"}, "TrainConfig.es_collision_penalty: must be a number"),
        ({"es_clearance": 0.5}, "TrainConfig.es_clearance: must be a number in"),
    ],
)
def test_bad_es_settings_name_the_field(tmp_path, kw, words) -> None:
    with pytest.raises(TrainConfigError, match=words):
        _cfg(tmp_path, "bad", **kw)


def test_a_resumed_es_run_continues_the_count(tmp_path) -> None:
    first = main(_cfg(tmp_path, "first", eval_freq=0))
    again = main(
        _cfg(tmp_path, "again", eval_freq=0, total_timesteps=6000, resume=first.model_path)
    )
    rows = _generations(tmp_path / "again" / "es.csv")
    assert int(rows[0]["timesteps"]) > first.num_timesteps
    assert again.num_timesteps >= 6000
    assert again.trained_timesteps == again.num_timesteps - first.num_timesteps


def test_with_link_age_the_search_includes_the_age_gain(tmp_path) -> None:
    env = {**ENV, "link_age": True, "delay_steps": 2}
    res = main(_cfg(tmp_path, "age", eval_freq=0, env=env))
    rows = _generations(tmp_path / "age" / "es.csv")
    from stable_baselines3 import PPO

    model = PPO.load(res.model_path, device="cpu")
    ex = model.policy.mlp_extractor
    assert ex.age and ex.g0.numel() == 6
    keys = ("g_v_re", "g_v_im", "g_p_re", "g_p_im", "g_a_re", "g_a_im")
    last = [float(rows[-1][k]) for k in keys]
    np.testing.assert_allclose(ex.g0.detach().numpy(), last, rtol=1e-6)
    assert abs(last[4]) + abs(last[5]) > 0  # the search moved the age gain off its 0 start


def test_holding_the_feed_forward_searches_the_position_gain_only(tmp_path) -> None:
    """gain_init="feedforward" starts at eq. (ff1)'s velocity gain with no position gain;
    es_search="position" keeps that velocity gain in every generation and moves g_p, and a
    resumed run knows its start."""
    from stable_baselines3 import PPO

    from cplx_marl.baselines.evaluate import complex_gain
    from cplx_marl.training.evaluate import make_env
    from cplx_marl.training.gain_policy import ff1_gains

    cfg = _cfg(tmp_path, "ff", eval_freq=0, gain_init="feedforward", es_search="position")
    res = main(cfg)
    rows = _generations(tmp_path / "ff" / "es.csv")
    env = make_env({"task": "track", "leaders": "scripted", "followers": "agents", **ENV})
    rc = env.unwrapped.resolved
    a = complex_gain(rc, "ff1")
    g_v = ff1_gains(a, rc.dt, rc.max_follower_speed, rc.length_scale)[0]
    for row in rows:
        assert float(row["g_v_re"]) == pytest.approx(g_v, rel=1e-6)
        assert float(row["g_v_im"]) == 0.0
    assert abs(float(rows[-1]["g_p_re"])) + abs(float(rows[-1]["g_p_im"])) > 0.01
    g0 = PPO.load(res.model_path, device="cpu").policy.mlp_extractor.g0.detach().numpy()
    np.testing.assert_allclose(g0[:2], [g_v, 0.0], rtol=1e-6)
    with pytest.raises(TrainConfigError, match="trained with gain_init=feedforward"):
        main(_cfg(tmp_path, "again", eval_freq=0, total_timesteps=6000, resume=res.model_path))


def test_the_collision_penalty_is_charged_once_per_episode_with_a_collision(tmp_path) -> None:
    """es_collision_penalty = P: an episode in which two agents collide scores P less than its
    return per follower; an episode without a collision is unchanged."""
    from stable_baselines3 import PPO

    from cplx_marl.training.es import GainScorer

    res = main(_cfg(tmp_path, "pen", eval_freq=0))
    model = PPO.load(res.model_path, device="cpu")
    # a safety radius wider than the formation: every step of every episode is a collision
    touching = {**ENV, "safety_radius": 50.0}
    for env, collides in ((ENV, False), (touching, True)):
        plain = GainScorer(_cfg(tmp_path, "x", env=env), model)
        charged = GainScorer(_cfg(tmp_path, "y", env=env, es_collision_penalty=500.0), model)
        theta = plain.start()
        a, b = plain.score(theta, [3, 4]), charged.score(theta, [3, 4])
        assert b == pytest.approx(a - (500.0 if collides else 0.0), rel=1e-9)
        assert charged.collided == (2 if collides else 0)


def test_with_gain_saturation_the_search_includes_log_zsat(tmp_path) -> None:
    """gain_saturation adds the policy's log z_s to the searched vector (also with the
    feed-forward held); es.csv reports z_s and the model keeps the CMA mean's."""
    from stable_baselines3 import PPO

    cfg = _cfg(
        tmp_path,
        "sat",
        eval_freq=0,
        gain_init="feedforward",
        es_search="position",
        gain_saturation=0.05,
        es_collision_penalty=100.0,
    )
    res = main(cfg)
    rows = _generations(tmp_path / "sat" / "es.csv")
    assert "z_sat" in rows[0] and "collision_episodes" in rows[0]
    zs = [float(r["z_sat"]) for r in rows]
    assert all(z > 0 for z in zs) and max(abs(z - 0.05) for z in zs) > 1e-4  # it moved
    ex = PPO.load(res.model_path, device="cpu").policy.mlp_extractor
    assert float(torch.exp(ex.log_zsat.detach())) == pytest.approx(zs[-1], rel=1e-5)
    assert all(0.0 <= float(r["collision_episodes"]) <= 1.0 for r in rows)
    with pytest.raises(TrainConfigError, match="trained with gain_saturation=0.05"):
        main(
            _cfg(
                tmp_path,
                "again",
                eval_freq=0,
                gain_init="feedforward",
                es_search="position",
                total_timesteps=6000,
                resume=res.model_path,
            )
        )


def test_a_clearance_charges_near_misses_in_proportion(tmp_path) -> None:
    """es_clearance = c: an episode whose smallest distance d stayed in [r, c r] is charged
    (c r - d) / ((c - 1) r) of the penalty, whatever its collisions flag says otherwise."""
    from stable_baselines3 import PPO

    from cplx_marl.training.es import GainScorer

    res = main(_cfg(tmp_path, "clr", eval_freq=0))
    model = PPO.load(res.model_path, device="cpu")
    plain = GainScorer(_cfg(tmp_path, "x"), model)
    theta = plain.start()
    base = plain.score(theta, [5])
    assert plain.collided == 0
    # the episode's own smallest distance and safety radius, measured as the scorer sees them
    env = plain.env
    obs, _ = env.reset(seed=5)
    r = float(env.resolved.safety_radius)
    d = np.inf
    while env.agents:
        names = list(obs)
        acts, _ = plain.policy.predict(np.stack([obs[a] for a in names]), deterministic=True)
        obs, _, _, _, infos = env.step(dict(zip(names, acts, strict=True)))
        d = min(d, infos[names[0]]["min_pairwise_distance"])
    c = 1.5 * d / r  # the clearance asked for lies above the distance kept
    charged = GainScorer(_cfg(tmp_path, "y", es_collision_penalty=100.0, es_clearance=c), model)
    expected = (c * r - d) / ((c - 1) * r)
    assert 0 < expected < 1
    assert charged.score(theta, [5]) == pytest.approx(base - 100.0 * expected, rel=1e-6)
    loose = GainScorer(_cfg(tmp_path, "z", es_collision_penalty=100.0, es_clearance=1.0), model)
    assert loose.score(theta, [5]) == pytest.approx(base, rel=1e-9)
