"""The vector envs with the analytical baselines driving the group that does not train.

:func:`cplx_marl.envs.vector.make_sb3_vec_env` trains one group (say the followers); when the
config makes the other group agents too (the leaders, by default for the follower group),
their policies must be given, because the envs layer does not import this one. These
wrappers give them: the baselines of :func:`~cplx_marl.baselines.make_baseline_policies`,
built from the resolved config (no second env), unless ``other_policies`` /
``follower_policies`` are passed.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from cplx_marl.envs import resolve
from cplx_marl.envs import vector as _vector
from cplx_marl.envs.config import FormationManeuverConfig
from cplx_marl.envs.random_formation import random_formations_of

from .evaluate import make_baseline_policies

__all__ = ["baseline_policies_for", "make_gym_vector_env", "make_sb3_vec_env"]


def baseline_policies_for(config: FormationManeuverConfig) -> dict[str, Any] | None:
    """``{agent: baseline policy}`` for every agent of ``config``; None if it has one group."""
    resolved = resolve(config)
    return make_baseline_policies(resolved) if len(resolved.kinds) > 1 else None


def make_sb3_vec_env(
    group: str,
    num_formations: int,
    seed: int | None = None,
    other_policies: Mapping[str, Any] | None = None,
    *,
    infos: str = "full",
    **env_kwargs: Any,
):
    """:func:`cplx_marl.envs.vector.make_sb3_vec_env`, the other group driven by the
    analytical baselines unless ``other_policies`` is given."""
    config = _vector.group_config(group, **env_kwargs)
    # random formations train one group alone (baselines are bound to one formation)
    if other_policies is None and random_formations_of(config) is None:
        other_policies = baseline_policies_for(config)
    return _vector.make_sb3_vec_env(
        group, num_formations, seed, other_policies, infos=infos, **env_kwargs
    )


def make_gym_vector_env(
    num_envs: int,
    seed: int | None = None,
    follower_policies: Mapping[str, Any] | None = None,
    **env_kwargs: Any,
):
    """:func:`cplx_marl.envs.vector.make_gym_vector_env`, follower agents (if any) driven by
    the analytical baselines unless ``follower_policies`` is given."""
    if follower_policies is None:
        follower_policies = baseline_policies_for(FormationManeuverConfig.from_kwargs(**env_kwargs))
    return _vector.make_gym_vector_env(num_envs, seed, follower_policies, **env_kwargs)
