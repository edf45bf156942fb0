"""The training envs' own arguments (``TrainConfig.train_env``, ``--train-set``).

A run may train on a wider distribution than the task it is scored on, e.g. goals further
to the side of the gap (``goal_offset``) as a curriculum. The policy trained there must run
on the evaluation envs, so the two must agree on every agent's spaces; this module checks
that before any training starts (SB3 and RLlib runs alike, so it imports neither).
"""

from __future__ import annotations

from .config import TrainConfig, TrainConfigError


def check_train_env(cfg: TrainConfig) -> None:
    """Raise :class:`TrainConfigError` when ``cfg.train_env`` changes an agent's space: a
    policy trained on the training envs must run on the evaluation envs (``cfg.env``)."""
    if not cfg.train_env:
        return
    from .evaluate import make_env

    envs = [make_env(kw).unwrapped for kw in (cfg.env_kwargs(), cfg.train_env_kwargs())]
    try:
        detail = _first_difference(*envs)
    finally:
        for e in envs:
            e.close()
    if detail is not None:
        keys = ", ".join(sorted(cfg.train_env))
        raise TrainConfigError(
            f"TrainConfig.train_env: ({keys}) changes {detail} of the env; the training "
            "envs must keep the evaluation envs' spaces"
        )


def _first_difference(ref, train) -> str | None:
    """The first agent list, agent space or state space in which ``train`` differs from
    ``ref``, in words; None if they agree."""
    if ref.possible_agents != train.possible_agents:
        return f"agents {train.possible_agents} against {ref.possible_agents}"
    for a in ref.possible_agents:
        for kind in ("observation", "action"):
            got, want = (getattr(e, f"{kind}_space")(a) for e in (train, ref))
            if got != want:
                return f"the {kind} space of {a!r}: {got} against {want}"
    if getattr(ref, "state_space", None) != getattr(train, "state_space", None):
        return f"the state space: {train.state_space} against {ref.state_space}"
    return None
