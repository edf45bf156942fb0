"""The policy interface shared by the analytical baselines and trained SB3 models."""

from __future__ import annotations

from typing import Any

import numpy as np


def blocks(layout: list[tuple[str, int]]) -> dict[str, slice]:
    """Observation layout ``[(name, size), ...]`` to ``{name: slice}``."""
    out, i = {}, 0
    for name, size in layout:
        out[name] = slice(i, i + size)
        i += size
    return out


class BaselinePolicy:
    """An analytical policy with the call shape of an SB3 model's ``predict``.

    Subclasses return velocities in world units and implement one of

    * :meth:`act_batch` on a batch of observations ``(b, k)`` -> ``(b, d)``, when the law is
      elementwise over agents (every row is one agent's own observation); :meth:`act` then
      evaluates it on a batch of one, so a batch gives exactly the row-by-row actions;
    * :meth:`act` on one observation ``(k,)`` -> ``(d,)``, for laws with per-agent state
      (e.g. a plan rebuilt from the observed mission); :meth:`act_batch` then loops.

    :meth:`predict` normalises by the agent's maximum speed and clips to the action box.
    """

    #: Speed of the agent at action 1 (per axis), set by the subclass.
    max_speed: float = 1.0

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if (
            cls.act is BaselinePolicy.act
            and cls.act_batch is BaselinePolicy.act_batch
            and not cls.__name__.startswith("_")
        ):
            raise TypeError(f"{cls.__name__} must implement act() or act_batch()")

    def act(self, obs: np.ndarray) -> np.ndarray:
        """World velocity ``(d,)`` of the agent with observation ``obs`` ``(k,)``."""
        return self.act_batch(obs[None])[0]

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """World velocities ``(b, d)`` for observations ``(b, k)`` (default: row by row)."""
        return np.stack([self.act(o) for o in obs])

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, None]:
        """``(action, None)`` like ``stable_baselines3`` ``BaseAlgorithm.predict``.

        Accepts one observation ``(k,)`` or a batch ``(b, k)`` (one vectorised call where the
        law is elementwise, see the class docstring).
        """
        obs = np.asarray(observation, dtype=float)
        if obs.ndim not in (1, 2) or not np.all(np.isfinite(obs)):
            bad = (
                ""
                if obs.ndim != 2 or np.all(np.isfinite(obs))
                else (f" (row {int(np.argwhere(~np.isfinite(obs))[0][0])} is not finite)")
            )
            raise ValueError(
                f"{type(self).__name__}.predict needs a finite 1-D observation "
                f"or a (b, k) batch, got shape {obs.shape}{bad}"
            )
        v = self.act(obs) if obs.ndim == 1 else self.act_batch(obs)
        action = np.clip(v / self.max_speed, -1.0, 1.0)
        return action.astype(np.float32), None
