r"""``formation_maneuver_v0`` in TorchRL: group maps and a ``PettingZooWrapper`` factory.

TorchRL stacks the agents of a group along one axis, so a group must hold agents with equal
spaces. Our agent names follow PettingZoo's ``<group>_<index>`` convention, so TorchRL's
default group map of a parallel env is already ``{"leader": [...], "follower": [...]}`` (or
``"commander"``); :func:`leader_follower_group_map` gives the same grouping explicitly, with
the commander in the ``"leaders"`` group (the agents that steer the formation) and group
names that do not depend on the leader action mode.

Example::

    from torchrl.envs.utils import check_env_specs
    from cplx_marl.envs.torchrl import make_torchrl_env

    env = make_torchrl_env(group_map="leader_follower", task="track", followers="agents")
    check_env_specs(env)
    rollout = env.rollout(50)     # TensorDict: rollout["leaders", "observation"] is (50, 3, 9)

``make_torchrl_env(..., num_envs=B)`` is the native batched env
:class:`~cplx_marl.envs.torchrl_batched.FormationTorchRLEnv` instead: B formations of the
batched engine stepped at once, ``batch_size (B,)``, the same keys and group maps with a
leading B, partial resets through ``"_reset"``.

TorchRL builds its per-agent ``info`` spec from the infos of the first reset and then writes
every step's infos into it, so the keys must not change: the env's reset infos carry the
``reward_<term>`` keys of its step infos (with zero values), so it wraps as it is.

Nothing is imported from torchrl at module level except in :func:`make_torchrl_env`, so the
group map helper works without torchrl.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from .torchrl_groups import GROUP_MAPS, _resolve_group_map, leader_follower_group_map

__all__ = ["GROUP_MAPS", "leader_follower_group_map", "make_torchrl_env"]


def make_torchrl_env(
    group_map: str | Mapping[str, list[str]] = "default",
    return_state: bool = True,
    seed: int | None = None,
    device: Any = "cpu",
    num_envs: int | None = None,
    **env_kwargs: Any,
):
    """A TorchRL env of ``formation_maneuver_v0``: serial wrapper or native batched env.

    With ``num_envs=None`` a ``torchrl.envs.PettingZooWrapper`` over
    ``formation_maneuver_v0.parallel_env``; with ``num_envs=B`` a
    :class:`~cplx_marl.envs.torchrl_batched.FormationTorchRLEnv` stepping B formations of
    the batched engine at once (``batch_size (B,)``, the same keys with a leading B, partial
    resets by ``"_reset"``; formation b seeded with ``seed + b``).

    Parameters
    ----------
    group_map : "default", "leader_follower" or mapping group -> agents
        ``"default"``: TorchRL's grouping by name prefix (``leader``, ``commander``,
        ``follower``); ``"leader_follower"``: :func:`leader_follower_group_map`; a mapping is
        passed to TorchRL as it is.
    return_state : bool
        Add the env's global ``state()`` (for centralised critics such as MAPPO's).
    seed : int, optional
        Seed of the first reset.
    device
        Torch device of the TensorDicts.
    num_envs : int, optional
        Number of formations of the batched env (an integer >= 1); None: the serial wrapper.
    **env_kwargs
        ``formation_maneuver_v0`` arguments.
    """
    if num_envs is not None:
        return _make_batched(group_map, return_state, seed, device, num_envs, env_kwargs)
    from torchrl.envs import PettingZooWrapper

    from .formation_maneuver_v0 import parallel_env

    env = parallel_env(**env_kwargs)
    groups = _resolve_group_map(group_map, env.possible_agents)
    return PettingZooWrapper(
        env=env,
        return_state=return_state,
        group_map=groups,
        categorical_actions=False,
        seed=seed,
        device=device,
    )


def _make_batched(group_map, return_state, seed, device, num_envs, env_kwargs):
    from .config import FormationManeuverConfig
    from .torchrl_batched import FormationTorchRLEnv, check_num_envs

    check_num_envs(num_envs)  # before building anything: the error names num_envs
    _resolve_group_map(group_map, [])  # a bad group_map fails before the engine is built
    env = FormationTorchRLEnv(
        FormationManeuverConfig.from_kwargs(**env_kwargs),
        num_envs,
        group_map,
        return_state=return_state,
        device=device,
    )
    if seed is not None:
        env.set_seed(seed)
    return env
