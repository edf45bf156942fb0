r"""The RLlib backend's configuration: :class:`RLlibConfig`, the SB3 path's
:class:`~cplx_marl.training.config.TrainConfig` plus the RLlib-specific fields.

Standard library only, so the command line's parser can build ``cplx-marl train``'s options
without Ray installed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .config import TrainConfig, _err

#: Policy mappings (see :mod:`cplx_marl.envs.rllib`).
MAPPINGS = ("shared", "group")


@dataclass
class RLlibConfig(TrainConfig):
    """:class:`TrainConfig` plus the RLlib fields; ``algo`` must be ``"ppo"``.

    Reused fields: ``learning_rate``, ``gamma``, ``n_epochs`` (PPO epochs), ``batch_size``
    (minibatch), ``ent_coef``, ``net_arch`` and ``n_steps`` (env steps per sub-env per
    iteration: the train batch is ``n_steps * sub-envs`` env steps). ``num_envs`` is the
    default of ``num_envs_per_env_runner``. Checkpoint and evaluation frequencies are in env
    steps and take effect at the end of the iteration that crosses them.
    """

    policy_mapping: str = "shared"
    """``"shared"``: one policy for all agents (their spaces must be equal); ``"group"``: one
    policy per agent group (``leader``, ``commander``, ``follower``)."""
    with_followers: bool = False
    """With ``group`` ``"leader"`` or ``"commander"``: the followers are learning agents too
    (``followers="agents"``), so ``policy_mapping="group"`` trains leaders and followers."""
    num_env_runners: int = 0
    """Remote EnvRunner actors (0: sample in the driver process)."""
    num_envs_per_env_runner: int | None = None
    """Formations per EnvRunner (gymnasium sync vector env); default ``num_envs``."""
    num_learners: int = 0
    """Remote Learner actors (0: learn in the driver process)."""
    address: str | None = None
    """Ray cluster to connect to (``"auto"``, ``"ray://host:10001"``, ``"host:6379"``); default
    the ``RAY_ADDRESS`` environment variable, else a new local instance."""
    num_cpus: int | None = None
    """CPUs of a new local Ray instance (default: all of the machine's)."""
    ship_project: bool = True
    """On a cluster: ship this project to the workers as a wheel in the ``runtime_env``."""
    runtime_env: dict[str, Any] = field(default_factory=dict)
    """Extra ``runtime_env`` entries (``pip``, ``env_vars``, ...) merged into the job's."""
    normalize_obs: bool = False
    """Not supported by the RLlib backend (must stay false)."""
    normalize_reward: bool = False
    """Not supported by the RLlib backend (must stay false)."""
    progress_bar: bool = False
    """Not used by the RLlib backend."""
    n_steps: int = 200
    """Env steps per sub-env per iteration (see the class docstring)."""

    def validate(self) -> None:
        """:meth:`TrainConfig.validate`, then the RLlib fields (``resume`` is a folder here)."""
        resume, self.resume = self.resume, None  # TrainConfig checks for an SB3 .zip file
        try:
            super().validate()
        finally:
            self.resume = resume
        if self.algo != "ppo":
            raise _err("algo", f"the rllib backend trains 'ppo' only, got {self.algo!r}")
        if self.sharing != "shared":
            raise _err(
                "sharing",
                "the rllib backend has no 'joint' leader policy; use "
                "policy_mapping 'shared' or 'group'",
            )
        if self.policy_mapping not in MAPPINGS:
            raise _err(
                "policy_mapping",
                f"must be one of {', '.join(map(repr, MAPPINGS))}, got {self.policy_mapping!r}",
            )
        if self.with_followers and self.group == "follower":
            raise _err("with_followers", "group 'follower' already trains the followers")
        if self.policy_mapping == "shared" and self.with_followers:
            raise _err(
                "policy_mapping",
                "'shared' needs equal spaces, but leaders and "
                "followers differ (with_followers=True): use 'group'",
            )
        for name in ("normalize_obs", "normalize_reward"):
            if getattr(self, name):
                raise _err(name, "not supported by the rllib backend; set it to false")
        if self.warm_start is not None:
            raise _err("warm_start", "not supported by the rllib backend (SB3 only)")
        for name, low in (("num_env_runners", 0), ("num_learners", 0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise _err(name, f"must be an integer >= {low}, got {value!r}")
        for name in ("num_envs_per_env_runner", "num_cpus"):
            value = getattr(self, name)
            if value is not None and (
                isinstance(value, bool) or not isinstance(value, int) or value < 1
            ):
                raise _err(name, f"must be an integer >= 1, got {value!r}")
        if not isinstance(self.runtime_env, dict):
            raise _err("runtime_env", f"must be a table, got {type(self.runtime_env).__name__}")
        if self.resume is not None and not Path(self.resume, "rllib_checkpoint.json").is_file():
            raise _err(
                "resume",
                f"{self.resume!r} is not an RLlib checkpoint folder (no rllib_checkpoint.json)",
            )

    def env_kwargs(self) -> dict[str, Any]:
        """:meth:`TrainConfig.env_kwargs`, with ``followers="agents"`` if ``with_followers``."""
        kw = super().env_kwargs()
        return {**kw, "followers": "agents"} if self.with_followers else kw

    @property
    def envs_per_runner(self) -> int:
        """``num_envs_per_env_runner``, default ``num_envs``."""
        return self.num_envs_per_env_runner or self.num_envs

    @property
    def train_batch_size(self) -> int:
        """Env steps per iteration: ``n_steps * envs_per_runner * max(num_env_runners, 1)``."""
        return self.n_steps * self.envs_per_runner * max(self.num_env_runners, 1)
