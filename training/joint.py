r"""MAPPO leaders and learned followers trained together in one run (``--group leader+follower``).

The route (why it is this one)
------------------------------
One SB3 ``PPO`` with :class:`~cplx_marl.training.mappo.MAPPOPolicy`, unchanged, over one
*heterogeneous* VecEnv, :class:`~cplx_marl.envs.joint_vector.JointFormationVecEnv`, whose
sub-envs are all (formation, agent) pairs of both groups. Each sub-env's observation is
``[local obs zero-padded to the larger group's size | one-hot(kind) | one-hot(slot) |
global state]``; ``MAPPOPolicy(local_dim=padded size, n_agents=2 + K)`` takes the two
one-hots together as its index block, so the actor reads ``[local | kind | slot]`` and the
centralised critic ``[kind | slot | global state]`` -- one actor for the six agents of
``paper_2d``, told apart by its id columns, and one critic. Both groups have velocity
actions of dimension d; a smaller action would read the first entries of the shared one.
Rollout buffer, GAE, ``VecNormalize``, ``save``/``load``, ``--resume`` are SB3's own.

The alternative, two SB3 models stepping one engine in lockstep, needs a hand-written
training loop (SB3's ``learn`` owns the env stepping; two models would each want to step
it), two rollout buffers kept in step, and two sets of callbacks and checkpoints. One model
over one VecEnv keeps ``cplx-marl train``, evaluation, checkpoints and resume as they are.
Costs of the single-model route: the followers' padded columns and the leaders' share one
``VecNormalize`` statistic per column (the id columns tell the actor which rows are which);
the two groups share the hidden layers.

Deployment needs only the local observation: :class:`JointActor` ``.predict(local_obs,
kind, slot)`` pads the observation, appends the two one-hots and zeros for the state (which
the actor never reads; a test checks it), normalises with the training statistics and
slices the kind's action; :class:`JointAgentPolicy` is one agent's ``predict(local_obs)``
for the PettingZoo env and ``cplx-marl evaluate``.

The run's config is :class:`JointTrainConfig`: :class:`~cplx_marl.training.config.TrainConfig`
with ``group = "leader+follower"``, which needs ``algo = "mappo"`` and ``env_version = 1``
and a scenario with at least two agents in each group (errors name the field).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .config import TrainConfig, _err

# The same names as cplx_marl.envs.joint_vector's (a test checks): kept here so that the
# command line can tell a joint run without importing the envs and SB3 (the RLlib venv).
#: The ``group`` of a run in which leaders and followers learn together.
JOINT_GROUP = "leader+follower"
#: The two groups, in sub-env order within a formation.
KINDS = ("leader", "follower")


# ---------------------------------------------------------------------- the config
@dataclass
class JointTrainConfig(TrainConfig):
    """:class:`TrainConfig` of a run in which leaders and followers learn together."""

    group: str = JOINT_GROUP
    algo: str = "mappo"
    env_version: int = 1

    def validate(self) -> None:
        if self.group != JOINT_GROUP:
            raise _err("group", f"JointTrainConfig is group {JOINT_GROUP!r}, got {self.group!r}")
        if self.algo != "mappo":
            raise _err(
                "algo",
                f"group {JOINT_GROUP!r} trains one MAPPO actor for both groups; it needs "
                f"algo 'mappo', got {self.algo!r}",
            )
        if self.env_version != 1:
            raise _err(
                "env_version",
                f"group {JOINT_GROUP!r} needs env_version 1 (the leaders' cooperation "
                f"observations and the team reward of formation_maneuver_v1), got "
                f"{self.env_version!r}",
            )
        if not isinstance(self.env, dict):
            raise _err("env", f"must be a table of env arguments, got {type(self.env).__name__}")
        followers = self.env.get("followers", "agents")
        if followers != "agents":
            raise _err(
                "env",
                f"'followers' is set by TrainConfig.group (group={JOINT_GROUP!r} makes "
                f"them agents); got followers={followers!r}",
            )
        # Every other check is the leader group's: its GROUP_ENV pins followers to
        # "analytical", so that key is left out while TrainConfig checks, and env_kwargs
        # (overridden below) puts "agents" back for the env's own validation.
        env, self.env = self.env, {k: v for k, v in self.env.items() if k != "followers"}
        self.group = "leader"
        try:
            super().validate()
        finally:
            self.group, self.env = JOINT_GROUP, env
        self._check_group_sizes()

    def _check_group_sizes(self) -> None:
        from cplx_marl.envs.cooperation import split_v1_kwargs
        from cplx_marl.envs.joint_vector import joint_config
        from cplx_marl.envs.spec import resolve

        config, _ = joint_config(**split_v1_kwargs(self.env_kwargs())[0])
        rc = resolve(config)
        counts = {"leader": rc.m, "follower": rc.n - rc.m}
        few = [kind for kind in KINDS if counts[kind] < 2]
        if few:
            raise _err(
                "group",
                f"{JOINT_GROUP!r} needs at least 2 agents in each group (one MAPPO actor "
                f"shared within a group); this scenario has {counts[few[0]]} {few[0]} per "
                "formation: use group 'leader' or 'follower'",
            )

    def env_kwargs(self) -> dict[str, Any]:
        kw = {
            "task": self.task,
            "leaders": "agents",
            "leader_action": "velocity",
            **self.env,
            "followers": "agents",
        }
        kw.setdefault("reward_sharing", "individual")
        return kw


def config_class(group: Any) -> type[TrainConfig]:
    """:class:`JointTrainConfig` for ``group == "leader+follower"``, else TrainConfig."""
    return JointTrainConfig if group == JOINT_GROUP else TrainConfig


def config_from_dict(data: dict[str, Any]) -> TrainConfig:
    """The config of a mapping (a run's ``config.json``), of the class its group needs."""
    return config_class(data.get("group")).from_dict(data)


def is_joint(cfg: TrainConfig) -> bool:
    return cfg.group == JOINT_GROUP


# ---------------------------------------------------------------------- training
def make_joint_train_env(cfg: TrainConfig, run_dir: Path, vecnormalize: str | Path | None = None):
    """The training env of a joint run: the joint VecEnv in ``VecMonitor`` (``monitor.csv``)
    and ``VecNormalize`` (loaded from ``vecnormalize`` on ``--resume``), as
    :func:`cplx_marl.training.envs.make_train_env` does for one group."""
    from cplx_marl.envs.joint_vector import make_joint_vec_env

    from .envs import wrap_train_env

    raw = make_joint_vec_env(cfg.num_envs, seed=cfg.seed, infos="episode", **cfg.train_env_kwargs())
    return wrap_train_env(raw, cfg, run_dir, vecnormalize)


def joint_vec_env(venv):
    """The :class:`~cplx_marl.envs.joint_vector.JointFormationVecEnv` under SB3 wrappers."""
    from cplx_marl.envs.joint_vector import JointFormationVecEnv

    inner = venv
    while not isinstance(inner, JointFormationVecEnv):
        inner = getattr(inner, "venv", None)
        if inner is None:
            raise TypeError(f"{type(venv).__name__} does not wrap a JointFormationVecEnv")
    return inner


def joint_policy_kwargs(venv, net_arch: list[int]) -> dict[str, Any]:
    """``policy_kwargs`` of the :class:`~cplx_marl.training.mappo.MAPPOPolicy` of a joint run:
    the actor reads the padded local columns and the id columns (kind and slot one-hots)."""
    inner = joint_vec_env(venv)
    return {"net_arch": list(net_arch), "local_dim": inner.local_dim, "n_agents": inner.id_dim}


# ---------------------------------------------------------------------- deployment
class JointActor:
    """The deployed actor of a joint run: ``predict(local_obs, kind, slot)``.

    ``counts`` are the agents per group ``{"leader": m, "follower": n_f}`` of the formation
    (the slot one-hot has ``m + n_f`` entries, leaders first), ``local_sizes`` each group's
    local observation size in training; ``normalize`` the training ``VecNormalize``'s
    observation transform (identity if None).
    """

    def __init__(
        self, model, counts: dict[str, int], local_sizes: dict[str, int], normalize=None
    ) -> None:
        from .mappo import MAPPOPolicy

        pol = model.policy
        if not isinstance(pol, MAPPOPolicy):
            raise TypeError(f"JointActor needs a model with MAPPOPolicy, got {type(pol).__name__}")
        self.model, self.normalize = model, normalize
        self.counts = {kind: int(counts[kind]) for kind in KINDS}
        self.k = sum(self.counts.values())
        self.local_sizes = {kind: int(local_sizes[kind]) for kind in KINDS}
        self.local_dim, self.id_dim = pol.local_dim, pol.n_agents
        if max(self.local_sizes.values()) != self.local_dim:
            raise ValueError(
                f"JointActor: local sizes {self.local_sizes} do not pad to the model's "
                f"{self.local_dim} local columns"
            )
        if self.id_dim != len(KINDS) + self.k:
            raise ValueError(
                f"JointActor: the model has {self.id_dim} id columns, a formation of "
                f"{self.counts} needs {len(KINDS) + self.k}"
            )
        self.size = int(model.observation_space.shape[0])
        self.action_dim = int(model.action_space.shape[0])

    def slot(self, kind: str, index: int) -> int:
        """Slot of ``{kind}_{index}`` in a formation (leaders first)."""
        if kind not in self.counts:
            raise ValueError(f"JointActor: kind must be one of {KINDS}, got {kind!r}")
        if not 0 <= index < self.counts[kind]:
            raise ValueError(
                f"JointActor: {kind} index must be in 0..{self.counts[kind] - 1}, got {index!r}"
            )
        return index if kind == "leader" else self.counts["leader"] + index

    def full(self, local_obs, kind: str, index: int) -> np.ndarray:
        """``[local padded | kind | slot | 0]`` rows ``(N, size)`` of local observations."""
        slot = self.slot(kind, index)
        local = np.atleast_2d(np.asarray(local_obs, dtype=np.float32))
        if local.ndim != 2 or local.shape[1] != self.local_sizes[kind]:
            raise ValueError(
                f"JointActor: {kind} observation has {local.shape[-1]} entries, the model "
                f"was trained on {self.local_sizes[kind]}"
            )
        out = np.zeros((local.shape[0], self.size), dtype=np.float32)
        out[:, : local.shape[1]] = local
        out[:, self.local_dim + KINDS.index(kind)] = 1.0
        out[:, self.local_dim + len(KINDS) + slot] = 1.0
        return out

    def predict(self, local_obs, kind: str, index: int, deterministic: bool = True):
        single = np.ndim(local_obs) == 1
        full = self.full(local_obs, kind, index)
        if self.normalize is not None:
            full = self.normalize(full)
        act, _ = self.model.predict(full, deterministic=deterministic)
        return (act[0] if single else act), None


class JointStep:
    """Every agent's action of one env step from one ``predict`` call.

    ``cplx-marl evaluate`` asks each agent's policy in turn; with six agents that is six
    forward passes per step. Under an :class:`~cplx_marl.training.policies.ObservationTap`
    the first agent's call computes all agents' actions from the tap's observations of the
    step and the others read them (the same actions: the actor reads only each row's own
    local and id columns). A call whose observation is not the tap's is computed on its own.
    """

    def __init__(self, actor: JointActor, tap, agents: dict[str, tuple[str, int]]) -> None:
        self.actor, self.tap, self.agents = actor, tap, agents
        self._key: tuple | None = None
        self._actions: dict[str, np.ndarray] = {}

    def action(self, agent: str, observation, deterministic: bool) -> np.ndarray | None:
        obs = self.tap.last_obs
        if agent not in obs or not np.array_equal(np.asarray(observation), obs[agent]):
            return None
        key = (id(obs), self.tap.steps, deterministic)
        if key != self._key:
            live = [a for a in self.agents if a in obs]
            rows = np.concatenate([self.actor.full(obs[a], *self.agents[a]) for a in live])
            if self.actor.normalize is not None:
                rows = self.actor.normalize(rows)
            acts, _ = self.actor.model.predict(rows, deterministic=deterministic)
            self._actions, self._key = dict(zip(live, acts, strict=True)), key
        return self._actions[agent]


class JointAgentPolicy:
    """Agent ``{kind}_{index}``'s deployed policy: SB3-style ``predict(local_obs)``, its
    action the first ``action_size`` entries of the shared action."""

    def __init__(
        self,
        actor: JointActor,
        kind: str,
        index: int,
        action_size: int,
        step: JointStep | None = None,
        name: str | None = None,
    ) -> None:
        actor.slot(kind, index)  # range check
        self.actor, self.kind, self.index = actor, kind, int(index)
        self.action_size = int(action_size)
        self.step, self.name = step, name or f"{kind}_{index}"

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        act = None if self.step is None else self.step.action(self.name, observation, deterministic)
        if act is None:
            act, _ = self.actor.predict(observation, self.kind, self.index, deterministic)
        return act[..., : self.action_size], None


def trained_layout(cfg: TrainConfig) -> dict[str, tuple[int, int]]:
    """``{kind: (local observation size, action size)}`` of the env a joint run trained on."""
    from cplx_marl.envs.joint_vector import make_joint_vec_env

    venv = make_joint_vec_env(1, **cfg.env_kwargs())
    return {kind: (venv.local_sizes[kind], venv.action_sizes[kind]) for kind in KINDS}
