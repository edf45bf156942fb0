"""TorchRL group maps of ``formation_maneuver_v0``: which agents TorchRL stacks together.

Standard library only, so the serial wrapper (:mod:`.torchrl`) and the native batched env
(:mod:`.torchrl_batched`) share it without importing each other, and it works without torchrl.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

#: Names accepted by :func:`make_torchrl_env` for ``group_map``.
GROUP_MAPS = ("default", "leader_follower")


def leader_follower_group_map(agents: Sequence[str]) -> dict[str, list[str]]:
    """``{"leaders": leader_* or commander_0, "followers": follower_*}``, empty groups left out.

    Parameters
    ----------
    agents : sequence of str
        ``possible_agents`` of a ``formation_maneuver_v0`` env (order kept within groups).
    """
    groups: dict[str, list[str]] = {"leaders": [], "followers": []}
    for a in agents:
        kind = a.rpartition("_")[0]
        if kind not in ("leader", "commander", "follower"):
            raise ValueError(
                f"agent {a!r} is not a formation_maneuver_v0 agent "
                "(leader_i, commander_0 or follower_i)"
            )
        groups["followers" if kind == "follower" else "leaders"].append(a)
    return {g: names for g, names in groups.items() if names}


def _resolve_group_map(
    group_map: str | Mapping[str, list[str]], agents: Sequence[str]
) -> dict[str, list[str]] | None:
    """TorchRL's group map for ``group_map``; None is TorchRL's default (by name prefix)."""
    if isinstance(group_map, str) and group_map == "default":
        return None
    if isinstance(group_map, str) and group_map == "leader_follower":
        return leader_follower_group_map(agents)
    if isinstance(group_map, Mapping):
        return {g: list(names) for g, names in group_map.items()}
    raise ValueError(
        f"group_map must be one of {', '.join(map(repr, GROUP_MAPS))} or a "
        f"mapping group -> agents, got {group_map!r}"
    )
