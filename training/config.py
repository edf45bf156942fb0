r"""The arguments of ``cplx-marl train``: one dataclass, one docstring per field (CleanRL style).

:class:`TrainConfig` is built from keyword arguments, from a TOML file
(:meth:`TrainConfig.from_toml`, unknown keys are errors) or from the command line
(:mod:`cplx_marl.training.cli`); :meth:`TrainConfig.validate` runs in ``__post_init__`` and
raises :class:`TrainConfigError` (a ``ValueError``) whose message starts with the field's
name. The environment arguments in :attr:`TrainConfig.env` are checked by the env's own
validated config (:class:`~cplx_marl.envs.config.FormationManeuverConfig`) before any
training starts.

Example TOML (every key is a field below; ``[env]`` holds ``formation_maneuver_v0``
arguments)::

    task = "passage"
    group = "commander"
    total_timesteps = 300000
    seed = 0

    [env]
    dt = 0.1
    follower_law = "ff1"
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cplx_marl.errors import FormationError

ALGOS = ("ppo", "sac", "td3", "mappo", "es")
POLICY_ARCHS = ("mlp", "ff1_gains")
GAIN_INITS = ("ff1", "zero", "feedforward")
#: What ``algo="es"`` searches (:mod:`cplx_marl.training.es`).
ES_SEARCHES = ("all", "position")
SHARINGS = ("shared", "joint")
LR_SCHEDULES = ("constant", "linear")


# TASKS, GROUPS and GROUP_ENV (the env arguments that ``group`` sets; giving them in ``env``
# would contradict it) are the env's own lists (cplx_marl.envs.config), read when needed:
# importing cplx_marl.envs loads PettingZoo, and this module must stay light for the command
# line's parser and the RLlib adapter.
def _env_lists():
    from cplx_marl.envs import config

    return config.TASKS, config.GROUPS, config.GROUP_ENV


def __getattr__(name: str):
    if name in ("TASKS", "GROUPS", "GROUP_ENV"):
        return dict(zip(("TASKS", "GROUPS", "GROUP_ENV"), _env_lists(), strict=True))[name]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["ALGOS", "SHARINGS", "TrainConfig", "TrainConfigError"]  # + TASKS, GROUPS, GROUP_ENV


class TrainConfigError(FormationError):
    """An invalid training argument; the message starts with ``TrainConfig.<field>``."""


def _is_number_in(value: Any, low: float, high: float, low_open: bool = False) -> bool:
    """Whether ``value`` is a real number (not a bool) in ``[low, high]`` (``(low, high]``
    with ``low_open``)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return False
    return (low < value if low_open else low <= value) and value <= high


def _err(name: str, message: str) -> TrainConfigError:
    return TrainConfigError(f"TrainConfig.{name}: {message}")


def merge_env(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """Env arguments ``over`` on top of ``base``; a table such as ``reward_weights`` is merged
    key by key, so ``reward_weights.success`` keeps the other weights."""
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, dict):
            v = {**(out[k] if isinstance(out.get(k), dict) else {}), **v}
        out[k] = v
    return out


@dataclass
class TrainConfig:
    """Arguments of one training run (``cplx-marl train``); defaults train study 1's commander."""

    task: str = "passage"
    """Env task: ``"passage"`` (pass a gap, study 1) or ``"track"`` (follow p*(t), study 2)."""
    group: str = "commander"
    """Agents that learn: ``"leader"`` (one velocity agent per leader), ``"commander"`` (the
    maneuver agent that sets beta, h, theta rates) or ``"follower"`` (leaders scripted)."""
    algo: str = "ppo"
    """``"ppo"``, ``"sac"`` or ``"td3"`` (stable-baselines3), or ``"mappo"``: SB3's PPO with a
    centralised critic on the global state and decentralised actors shared by the group's
    agents (:mod:`cplx_marl.training.mappo`; a group of several agents, ``sharing="shared"``),
    or ``"es"``: CMA-ES on the gains of ``policy_arch="ff1_gains"`` followers, scored on the
    whole formation's return (:mod:`cplx_marl.training.es`; ``total_timesteps`` counts
    agent-steps)."""
    sharing: str = "shared"
    """``"shared"``: one per-agent policy shared by the group's agents (sub-envs are
    (formation, agent) pairs); ``"joint"``: one policy over the whole leader group's joint
    observation and action (:class:`~cplx_marl.envs.wrappers.LeaderGroupEnv`)."""
    total_timesteps: int = 300_000
    """Environment timesteps to train for (SB3 counts one per sub-env step); with ``resume``,
    the total including the checkpoint's steps."""
    seed: int = 0
    """Seed of the policy initialisation and of the training episodes."""
    num_envs: int = 8
    """Parallel formations; with ``sharing="shared"`` SB3 sees ``num_envs * group size``
    sub-envs."""
    output_dir: str = "runs"
    """Folder that receives the run folder ``{task}_{group}__{algo}__{seed}__{time}``."""
    run_name: str | None = None
    """Run folder name; default ``{task}_{group}__{algo}__{seed}__{YYYYmmdd-HHMMSS}``."""
    env: dict[str, Any] = field(default_factory=dict)
    """Extra ``formation_maneuver_v0`` arguments (e.g. ``dt``, ``follower_law``,
    ``reward_weights``, ``observation_noise``); validated by the env's config."""
    train_env: dict[str, Any] = field(default_factory=dict)
    """Env arguments for the training envs only, on top of ``env`` (``--train-set``; TOML
    ``[train_env]``): a training distribution that differs from the task's, e.g. a wider
    ``goal_offset`` as a curriculum. The training evaluations, ``cplx-marl evaluate`` and
    the studies use ``env`` alone, so the run is scored on the task it is meant for. They
    must not change the spaces (an error naming the argument when training starts)."""
    learning_rate: float = 3e-4
    """Adam step size (the initial one with ``lr_schedule="linear"``)."""
    lr_schedule: str = "constant"
    """``"constant"``, or ``"linear"``: the step size decays linearly from ``learning_rate``
    to 0 over the run (SB3's progress_remaining; the PPO/MAPPO papers' default)."""
    gamma: float = 0.99
    """Discount factor, in (0, 1]."""
    n_steps: int = 256
    """PPO: steps per sub-env per rollout (the rollout has ``n_steps * sub-envs`` steps)."""
    batch_size: int = 256
    """Minibatch size (PPO: must divide the rollout size; SAC/TD3: replay minibatch)."""
    n_epochs: int = 10
    """PPO: optimisation epochs per rollout."""
    gae_lambda: float = 0.95
    """PPO: the GAE(lambda) parameter, in [0, 1]."""
    ent_coef: float = 0.0
    """PPO: entropy bonus coefficient."""
    buffer_size: int = 200_000
    """SAC/TD3: replay buffer size."""
    learning_starts: int = 1_000
    """SAC/TD3: random steps before the first gradient step."""
    net_arch: list[int] = field(default_factory=lambda: [64, 64])
    """Hidden layer sizes of the policy and value (or Q) networks."""
    policy_arch: str = "mlp"
    """PPO's policy: ``"mlp"`` (SB3's MlpPolicy), or ``"ff1_gains"`` for followers with the
    general observation layout: learned complex gains on the two terms of eq. (ff1)
    (:mod:`cplx_marl.training.gain_policy`; ``net_arch`` is then its critic; needs
    ``normalize_obs = false``)."""
    gain_init: str = "zero"
    """``policy_arch="ff1_gains"``: start the gains at 0 (``"zero"``), at per-agent eq.
    (ff1)'s (``"ff1"``: a residual policy on the law), or with eq. (ff1)'s velocity
    feed-forward and a zero position gain (``"feedforward"``: the feedback is to be found;
    :mod:`cplx_marl.training.es`, "Holding the feed-forward")."""
    gain_saturation: float | None = None
    """``policy_arch="ff1_gains"``: saturate the position term, ``g_p z_p / (1 + |z_p| /
    z_s)``, with ``z_s`` starting here and learned (``algo="es"`` searches ``log z_s`` with
    the gains); None: the linear term (:mod:`cplx_marl.training.gain_policy`)."""
    log_std_init: float = 0.0
    """PPO: initial log standard deviation of the Gaussian actions."""
    es_popsize: int = 8
    """``algo="es"``: CMA-ES candidates per generation (:mod:`cplx_marl.training.es`)."""
    es_episodes: int = 8
    """``algo="es"``: episodes per candidate and generation (the same seeds for all)."""
    es_sigma: float = 0.2
    """``algo="es"``: initial step size of the search distribution, in gain units (ff1's
    gains are about 0.3 and 0.6 at the study's action scale)."""
    es_search: str = "all"
    """``algo="es"``: search every learned constant (``"all"``), or hold the velocity gain
    ``g_v`` at its start and search the position gain (and the packet-age gain) only
    (``"position"``, with ``gain_init="feedforward"``: eq. (ff1)'s feed-forward kept)."""
    es_collision_penalty: float = 0.0
    """``algo="es"``: subtracted from a candidate's score for each of its episodes in which
    two agents came within ``safety_radius`` (once per episode, not divided by the followers
    as the env's per-step collision reward is; :mod:`cplx_marl.training.es`)."""
    es_clearance: float = 1.0
    """``algo="es"``: with ``c > 1`` an episode whose smallest pairwise distance ``d`` stayed
    below ``c x safety_radius`` is charged part of ``es_collision_penalty`` too, ``(c r - d) /
    ((c - 1) r)`` of it (all of it at a collision, ``d < r``): a margin the search keeps on
    its training draws, so that unseen ones keep ``r``. 1: collisions only."""
    normalize_obs: bool = True
    """Running mean/std observation normalisation (SB3 ``VecNormalize``, saved with the
    model as ``vecnormalize.pkl`` and applied again at evaluation)."""
    normalize_reward: bool = True
    """Scale rewards by a running estimate of the return's std (training only)."""
    eval_freq: int = 20_000
    """Timesteps between evaluations of the deterministic policy (0: no evaluation)."""
    eval_episodes: int = 10
    """Episodes per evaluation (seeds ``eval_seed, eval_seed + 1, ...``)."""
    eval_seed: int = 100_000
    """First seed of the evaluation episodes during training (disjoint from training)."""
    checkpoint_freq: int = 50_000
    """Timesteps between checkpoints in ``checkpoints/`` (0: none)."""
    resume: str | None = None
    """Checkpoint (``.zip``) to continue from; the step count continues from its steps. The
    resumed run trains with this config's hyperparameters (``learning_rate``, ``lr_schedule``,
    ``ent_coef``, ``n_steps``, ``batch_size``, ``n_epochs``, ``gamma``, ``gae_lambda``; SAC/TD3:
    ``batch_size``, ``buffer_size``, ``learning_starts``). The network is the checkpoint's, so
    ``net_arch``, ``policy_arch``, ``gain_init``, ``log_std_init`` and ``fused_adam`` must
    match it (an error naming the option otherwise), and with ``normalize_obs`` its
    VecNormalize file must be beside it."""
    progress_bar: bool = True
    """Show SB3's progress bar (needs ``tqdm`` and ``rich``)."""
    torch_threads: int = 1
    """``torch.set_num_threads``; 1 is fastest on small shared CPUs (2 for a run alone on
    two cores: docs/training-speed.md)."""
    fused_adam: bool = False
    """Adam with ``fused=True``: the same update computed in one pass over all parameters.
    Its rounding differs, so a run is deterministic for its seed but not equal to the
    unfused run; SB3 trainers only (not ``algo="es"``); a resumed run keeps its
    checkpoint's setting, and giving the other one is an error."""
    warm_start: str | None = None
    """``"scripted"``: before PPO, behaviour-clone the actor on the scripted leaders and fit
    the critic to their returns (:mod:`cplx_marl.training.warm_start`); task ``passage``,
    group ``leader``, algo ``ppo`` or ``mappo`` with ``sharing="shared"``, not with
    ``resume``. None: PPO from its random initialisation."""
    warm_start_steps: int = 6_000
    """``warm_start``: env steps of the demonstration rollout (each gives one row per
    sub-env; they do not count in ``total_timesteps``, their time counts in the wall time)."""
    warm_start_rounds: int = 3
    """``warm_start``: DAgger rounds. Round 1 is driven by the scripted leaders, each later
    one by the policy fitted so far, every state labelled with the scripted action; the fit
    after each round uses all rows so far."""
    warm_start_epochs: int = 5
    """``warm_start``: passes over the rows after each round."""
    warm_start_log_std: float = -1.0
    """``warm_start``: log standard deviation of the actions after the fit (the clone's
    exploration noise when PPO starts)."""
    kickstart_timesteps: int = 0
    """With ``warm_start``: the scripted leaders stay a teacher for PPO's first this many
    timesteps, with a pull that falls linearly to 0 (:mod:`cplx_marl.training.kickstart`);
    0: PPO alone after the warm start."""
    kickstart_epochs: int = 1
    """``kickstart_timesteps``: passes of the teacher's fit over each rollout."""
    teacher_plan_speed: float | None = None
    """``warm_start`` (and ``kickstart_timesteps``): the scripted teacher's plan moves with
    this peak target speed, a fraction of ``max_leader_speed`` in (0, 1]; None: the env's
    own plan (half the leader speed). The env, its time limit and its rewards are those of
    the run either way; only the demonstrations and the teacher's labels change."""
    device: str = "cpu"
    """Torch device (``"cpu"``, ``"cuda"``, ``"auto"``)."""
    verbose: int = 0
    """SB3 verbosity (0, 1 or 2)."""
    env_version: int = 0
    """0: ``formation_maneuver_v0``; 1: ``formation_maneuver_v1`` (leader observations for
    cooperation; its arguments ``reward_sharing``, ``sensing_radius``, ``k_nearest``,
    ``comm_graph`` go in ``env``)."""

    def __post_init__(self) -> None:
        self.validate()

    # ------------------------------------------------------------------ validation
    def _validate_policy_arch(self) -> None:
        choices = (
            ("policy_arch", POLICY_ARCHS),
            ("gain_init", GAIN_INITS),
            ("es_search", ES_SEARCHES),
        )
        for name, allowed in choices:
            if getattr(self, name) not in allowed:
                raise _err(
                    name,
                    f"must be one of {', '.join(map(repr, allowed))}, got {getattr(self, name)!r}",
                )
        lsi = self.log_std_init
        if not _is_number_in(lsi, -10, 2):
            raise _err("log_std_init", f"must be a number in [-10, 2], got {lsi!r}")
        if self.algo == "es":
            if self.policy_arch != "ff1_gains":
                raise _err(
                    "algo",
                    "'es' searches the gains of policy_arch 'ff1_gains'; set "
                    f"policy_arch = 'ff1_gains', got {self.policy_arch!r}",
                )
            for name, low in (("es_popsize", 2), ("es_episodes", 1)):
                v = getattr(self, name)
                if isinstance(v, bool) or not isinstance(v, int) or not low <= v <= 10_000:
                    raise _err(name, f"must be an integer in [{low}, 10000], got {v!r}")
            sig = self.es_sigma
            if not _is_number_in(sig, 0, 10, low_open=True):
                raise _err("es_sigma", f"must be a number in (0, 10], got {sig!r}")
            pen = self.es_collision_penalty
            if not _is_number_in(pen, 0, 1e6):
                raise _err("es_collision_penalty", f"must be a number in [0, 1e6], got {pen!r}")
            clr = self.es_clearance
            if not _is_number_in(clr, 1, 10):
                raise _err("es_clearance", f"must be a number in [1, 10], got {clr!r}")
            if self.es_search == "position" and self.gain_init == "zero":
                raise _err(
                    "es_search",
                    "'position' holds the velocity gain at its start, which gain_init "
                    "'zero' sets to 0; use gain_init 'feedforward' or 'ff1'",
                )
        zs = self.gain_saturation
        if zs is not None and not _is_number_in(zs, 1e-6, 10):
            raise _err("gain_saturation", f"must be None or a number in [1e-6, 10], got {zs!r}")
        if self.policy_arch == "mlp":
            if zs is not None:
                raise _err("gain_saturation", "saturates policy_arch 'ff1_gains'; got 'mlp'")
            return
        if self.algo not in ("ppo", "es") or self.group != "follower":
            raise _err(
                "policy_arch",
                f"'ff1_gains' is a follower policy for algo 'ppo' or 'es', got algo {self.algo!r} "
                f"and group {self.group!r}",
            )
        if self.env.get("observation_layout") != "general":
            raise _err(
                "policy_arch",
                "'ff1_gains' reads the general follower observation: it needs env "
                "observation_layout = 'general'",
            )
        if self.normalize_obs:
            raise _err(
                "policy_arch",
                "'ff1_gains' needs the raw observation; set normalize_obs = false",
            )

    def validate(self) -> None:
        """Check every field; raise :class:`TrainConfigError` naming the first bad one."""
        tasks, groups, _ = _env_lists()
        for name, allowed in (
            ("task", tasks),
            ("group", groups),
            ("algo", ALGOS),
            ("sharing", SHARINGS),
        ):
            value = getattr(self, name)
            if isinstance(value, str):
                value = value.lower()
                setattr(self, name, value)
            if value not in allowed:
                raise _err(name, f"must be one of {', '.join(map(repr, allowed))}, got {value!r}")
        if self.algo == "mappo" and self.sharing == "joint":
            raise _err(
                "algo",
                "'mappo' trains one actor shared by the group's agents with a "
                "centralised critic; it needs sharing='shared', got sharing='joint'",
            )
        if self.algo == "mappo" and self.group == "commander":
            raise _err(
                "algo",
                "'mappo' needs a group of several agents; group 'commander' is "
                "one agent per formation (use algo 'ppo')",
            )
        if isinstance(self.env_version, bool) or self.env_version not in (0, 1):
            raise _err("env_version", f"must be 0 or 1, got {self.env_version!r}")
        if self.sharing == "joint" and self.group == "follower":
            raise _err(
                "sharing",
                "'joint' is the leader group's joint policy "
                "(LeaderGroupEnv); followers learn with sharing='shared'",
            )
        for name, low in (
            ("total_timesteps", 1),
            ("num_envs", 1),
            ("n_steps", 2),
            ("batch_size", 2),
            ("n_epochs", 1),
            ("buffer_size", 1),
            ("learning_starts", 0),
            ("eval_freq", 0),
            ("eval_episodes", 1),
            ("checkpoint_freq", 0),
            ("torch_threads", 1),
            ("seed", 0),
            ("eval_seed", 0),
            ("verbose", 0),
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int):
                raise _err(name, f"must be an integer, got {value!r}")
            if value < low:
                raise _err(name, f"must be >= {low}, got {value}")
        for name, low, high in (
            ("learning_rate", 0.0, math.inf),
            ("gamma", 0.0, 1.0),
            ("ent_coef", -math.inf, math.inf),
        ):
            value = getattr(self, name)
            if (
                isinstance(value, bool)
                or not isinstance(value, int | float)
                or not math.isfinite(value)
            ):
                raise _err(name, f"must be a finite number, got {value!r}")
            if name != "ent_coef" and not (low < value <= high):
                raise _err(name, f"must be in ({low:g}, {high:g}], got {value!r}")
        if self.ent_coef < 0:
            raise _err("ent_coef", f"must be >= 0, got {self.ent_coef!r}")
        lam = self.gae_lambda
        if (
            isinstance(lam, bool)
            or not isinstance(lam, int | float)
            or not (math.isfinite(lam) and 0.0 <= lam <= 1.0)
        ):
            raise _err("gae_lambda", f"must be a number in [0, 1], got {lam!r}")
        self._validate_policy_arch()
        if self.lr_schedule not in LR_SCHEDULES:
            raise _err(
                "lr_schedule",
                f"must be one of {', '.join(map(repr, LR_SCHEDULES))}, got {self.lr_schedule!r}",
            )
        if (
            not isinstance(self.net_arch, list | tuple)
            or not self.net_arch
            or any(isinstance(h, bool) or not isinstance(h, int) or h < 1 for h in self.net_arch)
        ):
            raise _err(
                "net_arch",
                f"must be a non-empty list of positive layer sizes, got {self.net_arch!r}",
            )
        self.net_arch = list(self.net_arch)
        for name in ("normalize_obs", "normalize_reward", "progress_bar", "fused_adam"):
            if not isinstance(getattr(self, name), bool):
                raise _err(name, f"must be true or false, got {getattr(self, name)!r}")
        for name in ("output_dir", "device"):
            if not isinstance(getattr(self, name), str) or not getattr(self, name):
                raise _err(name, f"must be a non-empty string, got {getattr(self, name)!r}")
        if self.run_name is not None and (
            not isinstance(self.run_name, str) or not self.run_name or "/" in self.run_name
        ):
            raise _err("run_name", f"must be a folder name without '/', got {self.run_name!r}")
        if self.fused_adam and self.algo == "es":
            raise _err("fused_adam", "algo 'es' has no gradient optimizer to fuse")
        if self.resume is not None and not Path(self.resume).is_file():
            raise _err("resume", f"checkpoint {self.resume!r} does not exist")
        self._validate_warm_start()
        self._validate_env()

    def _validate_warm_start(self) -> None:
        for name, low, high in (
            ("warm_start_steps", 1, 100_000),
            ("warm_start_rounds", 1, 100),
            ("warm_start_epochs", 1, 1_000),
            ("kickstart_timesteps", 0, 10**12),
            ("kickstart_epochs", 1, 1_000),
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not low <= v <= high:
                raise _err(name, f"must be an integer in [{low}, {high}], got {v!r}")
        lsd = self.warm_start_log_std
        if not _is_number_in(lsd, -10, 2):
            raise _err("warm_start_log_std", f"must be a number in [-10, 2], got {lsd!r}")
        v = self.teacher_plan_speed
        if v is not None and not _is_number_in(v, 0, 1, low_open=True):
            raise _err(
                "teacher_plan_speed", f"must be a fraction of max_leader_speed in (0, 1], got {v!r}"
            )
        if self.warm_start is None:
            for name in ("kickstart_timesteps", "teacher_plan_speed"):
                if getattr(self, name):
                    raise _err(name, "the teacher is the warm start's: set warm_start")
            return
        if self.warm_start != "scripted":
            raise _err("warm_start", f"must be 'scripted' or unset, got {self.warm_start!r}")
        if (self.task, self.group, self.sharing) != ("passage", "leader", "shared") or (
            self.algo not in ("ppo", "mappo") or self.policy_arch != "mlp"
        ):
            raise _err(
                "warm_start",
                "'scripted' imitates the scripted passage leaders: it needs task 'passage', "
                "group 'leader', algo 'ppo' or 'mappo', sharing 'shared' and policy_arch "
                f"'mlp', got task {self.task!r}, group {self.group!r}, algo {self.algo!r}, "
                f"sharing {self.sharing!r}, policy_arch {self.policy_arch!r}",
            )
        if self.resume is not None:
            raise _err("warm_start", "a resumed run continues its checkpoint; drop warm_start")

    def _validate_env(self) -> None:
        group_env = _env_lists()[2][self.group]
        for name in ("env", "train_env"):
            table = getattr(self, name)
            if not isinstance(table, dict):
                raise _err(
                    name,
                    f"must be a table of formation_maneuver_v0 arguments, got "
                    f"{type(table).__name__}",
                )
            clash = sorted(k for k in group_env if k in table and table[k] != group_env[k])
            if clash or "task" in table:
                key = clash[0] if clash else "task"
                raise _err(
                    name,
                    f"{key!r} is set by TrainConfig.{'group' if clash else 'task'}"
                    f" (group={self.group!r}); remove it from {name}",
                )
            if "render_mode" in table:
                raise _err(name, "'render_mode' is not a training argument")
        self._validate_env_kwargs("env", self.env_kwargs())
        if self.train_env:
            self._validate_env_kwargs("train_env", self.train_env_kwargs())

    def _validate_env_kwargs(self, name: str, kwargs: dict[str, Any]) -> None:
        from cplx_marl.envs.config import FormationManeuverConfig
        from cplx_marl.envs.cooperation import CooperationConfig, split_v1_kwargs

        v0, v1 = split_v1_kwargs(kwargs)
        if v1 and self.env_version != 1:
            raise _err(
                name, f"{sorted(v1)[0]!r} is a formation_maneuver_v1 argument; set env_version = 1"
            )
        try:
            FormationManeuverConfig.from_kwargs(**v0)
            CooperationConfig.from_kwargs(**v1).check_task(self.task)
        except FormationError as exc:
            raise _err(name, str(exc)) from None

    # ------------------------------------------------------------------ derived
    def env_kwargs(self) -> dict[str, Any]:
        """All env arguments of this run (task, group's modes, env); a v1 run always has
        ``reward_sharing``, which is how the env builders tell v1 (v0 has no such argument)."""
        kw = {"task": self.task, **_env_lists()[2][self.group], **self.env}
        if self.env_version == 1:
            kw.setdefault("reward_sharing", "individual")
        return kw

    def train_env_kwargs(self) -> dict[str, Any]:
        """:meth:`env_kwargs` with :attr:`train_env` on top (a table such as
        ``reward_weights`` is merged key by key): the arguments of the training envs."""
        return merge_env(self.env_kwargs(), self.train_env)

    @property
    def label(self) -> str:
        """``{task}_{group}``, the ``task`` part of the run name."""
        return f"{self.task}_{self.group}"

    # ------------------------------------------------------------------ I/O
    def to_dict(self) -> dict[str, Any]:
        """Plain dict of all fields (``None`` fields included)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainConfig:
        """Build from a mapping; unknown keys raise :class:`TrainConfigError`."""
        names = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(data) - set(names))
        if unknown:
            raise TrainConfigError(
                f"TrainConfig: unknown key {unknown[0]!r}; keys are {', '.join(names)}"
            )
        return cls(**data)

    @classmethod
    def from_toml(cls, path: str | Path) -> TrainConfig:
        """Load a TOML file (keys = field names, ``[env]`` table = env arguments)."""
        try:
            with open(path, "rb") as fh:
                data = tomllib.load(fh)
        except tomllib.TOMLDecodeError as exc:
            raise TrainConfigError(f"{path}: not valid TOML: {exc}") from None
        try:
            return cls.from_dict(data)
        except TrainConfigError as exc:
            raise TrainConfigError(f"{path}: {exc}") from None

    def to_toml(self) -> str:
        """TOML text that :meth:`from_toml` reads back to an equal config (``None`` omitted)."""
        lines, tables = [], []
        for key, value in self.to_dict().items():
            if value is None:
                continue
            if isinstance(value, dict):
                tables.append((key, value))
            else:
                lines.append(f"{key} = {_toml_value(value)}")
        for key, table in tables:
            lines.append(f"\n[{key}]")
            nested = []
            for k, v in table.items():
                if isinstance(v, dict):
                    nested.append((k, v))
                elif v is not None:
                    lines.append(f"{k} = {_toml_value(v)}")
            for k, v in nested:
                lines.append(f"\n[{key}.{k}]")
                lines += [f"{kk} = {_toml_value(vv)}" for kk, vv in v.items()]
        return "\n".join(lines) + "\n"

    def save(self, folder: str | Path) -> None:
        """Write ``config.toml`` and ``config.json`` (the resolved config) into ``folder``."""
        folder = Path(folder)
        (folder / "config.toml").write_text(self.to_toml())
        (folder / "config.json").write_text(json.dumps(self.to_dict(), indent=2) + "\n")


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} to TOML")
