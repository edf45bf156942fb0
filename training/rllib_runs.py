r"""Trained RLlib runs as policies: :func:`load_rllib_run` for ``cplx-marl evaluate``.

:class:`RLlibPolicy` gives an RLlib ``RLModule`` SB3's ``predict`` call shape;
:class:`RLlibRun` (a :class:`~cplx_marl.training.policies.LoadedRun`) maps agents to them by
the run's policy mapping. Ray and torch are imported inside the functions.
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .rllib_config import RLlibConfig


class RLlibPolicy:
    """An RLlib ``RLModule`` with SB3's ``predict`` call shape, for one agent's observation.

    Parameters
    ----------
    module : ray.rllib.core.rl_module.RLModule
        A torch module of the policy (from a checkpoint or a live algorithm).
    """

    def __init__(self, module) -> None:
        self.module = module
        self._dist = module.get_inference_action_dist_cls()

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """``(action, None)``: the distribution's mode (or a sample), clipped to [-1, 1]."""
        import torch

        obs = torch.as_tensor(np.asarray(observation, dtype=np.float32)[None])
        with torch.no_grad():
            out = self.module.forward_inference({"obs": obs})
            dist = self._dist.from_logits(out["action_dist_inputs"])
            if deterministic:
                dist = dist.to_deterministic()
            action = dist.sample()[0].numpy()
        return np.clip(action, -1.0, 1.0).astype(np.float32), None


@functools.cache
def _rllib_run_class() -> type:
    from .policies import LoadedRun, ObservationTap

    @dataclass
    class RLlibRun(LoadedRun):
        """A trained RLlib run: ``policy`` maps policy id -> :class:`RLlibPolicy`."""

        def policies(self, tap: ObservationTap) -> dict[str, object]:
            """``{agent: policy}`` by the run's policy mapping, for the agents under ``tap``."""
            from cplx_marl.envs.rllib import mapping_fn

            fn = mapping_fn(self.config.policy_mapping)
            return {
                a: self.policy[fn(a)] for a in tap.unwrapped.possible_agents if fn(a) in self.policy
            }

    RLlibRun.__module__, RLlibRun.__qualname__ = __name__, "RLlibRun"
    return RLlibRun


def __getattr__(name: str):
    if name == "RLlibRun":  # a LoadedRun subclass, built when first asked for
        return _rllib_run_class()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def is_rllib_run(path: str | Path) -> bool:
    """Whether ``path`` is an RLlib run folder (``config.json`` says ``backend = "rllib"``)
    or an RLlib checkpoint folder inside one."""
    p = Path(path)
    if (p / "rllib_checkpoint.json").is_file():
        p = p.parent.parent if p.parent.name == "checkpoints" else p.parent
    cfg = p / "config.json"
    return cfg.is_file() and json.loads(cfg.read_text()).get("backend") == "rllib"


def load_rllib_run(path: str | Path, best: bool = True):
    """Load an RLlib run folder (``best_checkpoint/`` if ``best``, else ``checkpoint/``) or a
    checkpoint folder of one as an :class:`RLlibRun`; no Ray instance needed."""
    from ray.rllib.core import (
        COMPONENT_LEARNER,
        COMPONENT_LEARNER_GROUP,
        COMPONENT_RL_MODULE,
    )
    from ray.rllib.core.rl_module import RLModule

    p = Path(path)
    if (p / "rllib_checkpoint.json").is_file():
        ckpt = p
        run = p.parent.parent if p.parent.name == "checkpoints" else p.parent
    else:
        run = p
        names = (["best_checkpoint"] if best else []) + ["checkpoint"]
        ckpt = next((p / n for n in names if (p / n / "rllib_checkpoint.json").is_file()), None)
        if ckpt is None:
            raise FileNotFoundError(
                f"{p}: no RLlib checkpoint/ or best_checkpoint/ in this run folder"
            )
    data = json.loads((run / "config.json").read_text())
    data.pop("backend", None)
    data["resume"] = None
    cfg = RLlibConfig.from_dict(data)
    modules = ckpt / COMPONENT_LEARNER_GROUP / COMPONENT_LEARNER / COMPONENT_RL_MODULE
    policy = {
        m.name: RLlibPolicy(RLModule.from_checkpoint(m))
        for m in sorted(modules.iterdir())
        if m.is_dir()
    }
    return _rllib_run_class()(policy=policy, config=cfg, path=ckpt)
