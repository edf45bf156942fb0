r"""A native batched TorchRL env over :class:`~cplx_marl.envs.batched.FormationBatch`.

:class:`FormationTorchRLEnv` steps B formations in one vectorised call of the batched engine
(no Python loop over formations, no PettingZoo dicts) and lays its TensorDicts out as
``torchrl.envs.PettingZooWrapper`` does over ``formation_maneuver_v0.parallel_env``, with a
leading batch axis B (``batch_size == (B,)``):

======================================  ===============  =======================================
key                                     shape            dtype / meaning
======================================  ===============  =======================================
``(group, "observation")``              (B, k, obs)      float32
``(group, "info", name)``               (B, k)           float32: ``reward_<term>``, ``t``,
                                                         ``min_pairwise_distance``,
                                                         ``collision`` (``success`` in passage)
``"state"``                             (B, S)           float32, with ``return_state=True``
``(group, "action")``                   (B, k, a)        float32 in [-1, 1]
``(group, "reward")``                   (B, k, 1)        float32
``(group, "done" | "terminated" |       (B, k, 1)        bool, the formation's flags
"truncated")``
``"done" | "terminated" | "truncated"`` (B, 1)           bool
======================================  ===============  =======================================

k is the number of agents in the group. Group maps are those of
:func:`cplx_marl.envs.torchrl.make_torchrl_env` (``"default"``: ``leader`` / ``commander`` /
``follower``; ``"leader_follower"``: ``leaders`` / ``followers``; or a mapping whose groups
each hold agents of one kind).

Episodes. ``_step`` never resets: a formation that terminated (passage success, or a
collision with ``terminate_on_collision``) or reached ``max_cycles`` (truncated) reports
``done`` and waits. TorchRL's ``step_and_maybe_reset`` (rollouts with
``break_when_any_done=False``, collectors) then calls ``_reset`` with a ``"_reset"`` mask
``(B, 1)`` (or per-group masks ``(B, k, 1)``; a formation is reset if any of its masks is
set) and only those formations start new episodes; the rows of the others carry their
current observations and flags and are kept from the input by TorchRL. No mask resets all.

Seeding. ``set_seed(s)`` seeds formation b with ``s + b`` at its next reset (the convention
of :mod:`cplx_marl.envs.vector`), so after ``set_seed(s)`` and ``reset()`` formation b
replays the episode ``formation_maneuver_v0.parallel_env(...).reset(seed=s + b)`` gives, for
the same actions. Later episodes continue each formation's own generator.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from .batched import FormationBatch, StepResult
from .config import ConfigError, FormationManeuverConfig
from .torchrl_groups import _resolve_group_map

__all__ = ["FormationTorchRLEnv", "check_num_envs"]


def check_num_envs(num_envs: object) -> int:
    """``num_envs`` as an int >= 1, else a ConfigError (a ValueError) naming it."""
    if isinstance(num_envs, bool) or not isinstance(num_envs, int | np.integer) or num_envs < 1:
        raise ConfigError(
            f"num_envs must be an integer >= 1 (or None for the serial "
            f"PettingZooWrapper), got {num_envs!r}"
        )
    return int(num_envs)


def agent_names(engine: FormationBatch) -> list[tuple[str, str, int]]:
    """``(agent, kind, index within kind)`` in ``possible_agents`` order."""
    return [(f"{kind}_{i}", kind, i) for kind in engine.kinds for i in range(engine.counts[kind])]


class FormationTorchRLEnv(EnvBase):
    """B formations of ``formation_maneuver_v0`` as one TorchRL env (module docstring).

    Parameters
    ----------
    config : FormationManeuverConfig
    num_envs : int
        B >= 1 formations.
    group_map : "default", "leader_follower" or mapping group -> agents
        As :func:`cplx_marl.envs.torchrl.make_torchrl_env`; each group holds agents of one
        kind (equal spaces), every agent in exactly one group.
    return_state : bool
        Add the global ``"state"`` ``(B, S)``.
    device
        Device of the output tensors (the engine computes in numpy on the CPU).
    """

    def __init__(
        self,
        config: FormationManeuverConfig,
        num_envs: int,
        group_map: str | Mapping[str, Sequence[str]] = "default",
        return_state: bool = True,
        device: Any = "cpu",
    ) -> None:
        B = check_num_envs(num_envs)
        self.engine = eng = FormationBatch(config, B)
        super().__init__(device=device, batch_size=torch.Size([B]))
        self.B = B
        self.return_state = bool(return_state)
        agents = [a for a, _, _ in agent_names(eng)]
        groups = _resolve_group_map(group_map, agents)
        if groups is None:  # TorchRL's default: by name prefix, i.e. by agent kind
            groups = {
                kind: [a for a in agents if a.rpartition("_")[0] == kind] for kind in eng.kinds
            }
        self.group_map = self._check_group_map(groups)
        #: group -> (kind, agent indices within the kind)
        self._groups: dict[str, tuple[str, np.ndarray]] = {}
        kinds = {a: (kind, i) for a, kind, i in agent_names(eng)}
        for g, names in self.group_map.items():
            self._groups[g] = (
                kinds[names[0]][0],
                np.array([kinds[a][1] for a in names], dtype=np.intp),
            )
        self._info_keys = list(eng.reward_keys) + ["t", "min_pairwise_distance", "collision"]
        if eng.missions is not None:
            self._info_keys.append("success")
        self._make_specs()
        self._pending_seeds: list[int | None] = [None] * B
        # last observations / state / flags of every formation (rows of partial resets)
        self._obs: dict[str, np.ndarray] | None = None
        self._state: np.ndarray | None = None
        self._terminated = np.zeros(B, dtype=bool)
        self._truncated = np.zeros(B, dtype=bool)

    # ------------------------------------------------------------------ construction
    def _check_group_map(self, group_map: Mapping[str, Sequence[str]]) -> dict[str, list[str]]:
        if not isinstance(group_map, Mapping) or not group_map:
            raise ConfigError(
                f"group_map must be a non-empty mapping group -> agents, got {group_map!r}"
            )
        agents = {a: kind for a, kind, _ in agent_names(self.engine)}
        out: dict[str, list[str]] = {}
        seen: set[str] = set()
        for g, names in group_map.items():
            names = list(names)
            if not isinstance(g, str) or not names:
                raise ConfigError(f"group_map: group {g!r} must be a name with at least one agent")
            for a in names:
                if a not in agents:
                    raise ConfigError(
                        f"group_map: group {g!r} has {a!r}, which is not an "
                        f"agent of this env ({', '.join(agents)})"
                    )
                if a in seen:
                    raise ConfigError(f"group_map: agent {a!r} is in more than one group")
                seen.add(a)
            kinds = {agents[a] for a in names}
            if len(kinds) > 1:
                raise ConfigError(
                    f"group_map: group {g!r} mixes agent kinds "
                    f"{sorted(kinds)}; a group holds agents with equal spaces"
                )
            out[g] = names
        missing = [a for a in agents if a not in seen]
        if missing:
            raise ConfigError(
                f"group_map leaves out {', '.join(missing)}: every agent needs "
                "a group (the engine steps all agents)"
            )
        return out

    def _make_specs(self) -> None:
        eng, B, dev = self.engine, self.B, self.device
        obs = Composite(shape=(B,), device=dev)
        act = Composite(shape=(B,), device=dev)
        rew = Composite(shape=(B,), device=dev)
        flags = ("done", "terminated", "truncated")
        done = Composite(
            {f: Categorical(2, (B, 1), dtype=torch.bool, device=dev) for f in flags},
            shape=(B,),
            device=dev,
        )
        for g, (kind, rows) in self._groups.items():
            k = len(rows)
            info = Composite(
                {
                    key: Unbounded((B, k), dtype=torch.float32, device=dev)
                    for key in self._info_keys
                },
                shape=(B, k),
                device=dev,
            )
            obs[g] = Composite(
                observation=Unbounded(
                    (B, k, eng.obs_model.size(kind)), dtype=torch.float32, device=dev
                ),
                info=info,
                shape=(B, k),
                device=dev,
            )
            act[g] = Composite(
                action=Bounded(
                    -1.0, 1.0, (B, k, eng.action_sizes[kind]), dtype=torch.float32, device=dev
                ),
                shape=(B, k),
                device=dev,
            )
            rew[g] = Composite(
                reward=Unbounded((B, k, 1), dtype=torch.float32, device=dev),
                shape=(B, k),
                device=dev,
            )
            done[g] = Composite(
                {f: Categorical(2, (B, k, 1), dtype=torch.bool, device=dev) for f in flags},
                shape=(B, k),
                device=dev,
            )
        if self.return_state:
            obs["state"] = Unbounded(
                (B, eng.obs_model.size("state")), dtype=torch.float32, device=dev
            )
        self.observation_spec = obs
        self.action_spec = act
        self.reward_spec = rew
        self.done_spec = done

    # ------------------------------------------------------------------ output
    def _tensor(self, a: np.ndarray) -> torch.Tensor:
        t = torch.from_numpy(np.require(a, np.float32, ("C", "W")))
        return t if self.device is None or self.device.type == "cpu" else t.to(self.device)

    def _flags(self, a: np.ndarray) -> torch.Tensor:
        t = torch.from_numpy(np.require(a, bool, ("C", "W")))
        return t if self.device is None or self.device.type == "cpu" else t.to(self.device)

    def _output(
        self,
        terms: dict[str, dict[str, np.ndarray]] | None,
        rewards: dict[str, np.ndarray] | None,
        diag: dict[str, np.ndarray],
    ) -> TensorDictBase:
        """The TensorDict of one step (``rewards`` given) or reset (reward terms 0)."""
        B = self.B
        term, trunc = self._terminated, self._truncated
        done = term | trunc
        src: dict[str, Any] = {
            "done": self._flags(done[:, None]),
            "terminated": self._flags(term[:, None]),
            "truncated": self._flags(trunc[:, None]),
        }
        for g, (kind, rows) in self._groups.items():
            k = len(rows)
            info = {}
            for key in self._info_keys:
                if key in diag:
                    v = np.broadcast_to(diag[key][:, None], (B, k))
                elif terms is None:
                    v = np.zeros((B, k), dtype=np.float32)
                else:
                    v = terms[kind][key][:, rows]
                info[key] = self._tensor(v)
            group: dict[str, Any] = {
                "observation": self._tensor(self._obs[kind][:, rows]),
                "info": TensorDict(info, batch_size=(B, k), device=self.device),
                "done": self._flags(np.broadcast_to(done[:, None, None], (B, k, 1))),
                "terminated": self._flags(np.broadcast_to(term[:, None, None], (B, k, 1))),
                "truncated": self._flags(np.broadcast_to(trunc[:, None, None], (B, k, 1))),
            }
            if rewards is not None:
                group["reward"] = self._tensor(rewards[kind][:, rows, None])
            src[g] = TensorDict(group, batch_size=(B, k), device=self.device)
        if self.return_state:
            src["state"] = self._tensor(self._state)
        return TensorDict(src, batch_size=(B,), device=self.device)

    # ------------------------------------------------------------------ EnvBase API
    def _set_seed(self, seed: int | None) -> None:
        """Formation b gets ``seed + b`` at its next reset; ``None`` leaves the streams."""
        if seed is None:
            self._pending_seeds = [None] * self.B
        else:
            self._pending_seeds = [int(seed) + b for b in range(self.B)]

    def _reset_mask(self, tensordict: TensorDictBase | None) -> np.ndarray:
        if tensordict is None:
            return np.ones(self.B, dtype=bool)
        mask, found = np.zeros(self.B, dtype=bool), False
        for key in ("_reset", *((g, "_reset") for g in self._groups)):
            r = tensordict.get(key, None)
            if r is not None:
                found = True
                mask |= r.reshape(self.B, -1).any(-1).cpu().numpy()
        return mask if found else np.ones(self.B, dtype=bool)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        eng = self.engine
        mask = self._reset_mask(tensordict)
        if self._obs is None:  # first reset: every formation starts
            mask[:] = True
        idx = np.flatnonzero(mask)
        if len(idx):
            self._reset_formations(idx)
        dmin, collide, success = eng.diagnostics()
        diag = {"t": eng.t, "min_pairwise_distance": dmin, "collision": collide.any(axis=1)}
        if success is not None:
            diag["success"] = success
        return self._output(None, None, diag)

    def _reset_formations(self, idx: np.ndarray) -> None:
        eng = self.engine
        seeds = [self._pending_seeds[b] for b in idx]
        for b in idx:
            self._pending_seeds[b] = None
        fresh = eng.reset(idx, seeds)
        if self._obs is None or len(idx) == self.B:
            self._obs = fresh
        else:
            for kind in fresh:
                self._obs[kind][idx] = fresh[kind]
        if self.return_state:
            if self._state is None or len(idx) == self.B:
                self._state = eng.state()
            else:
                self._state[idx] = eng.state(idx)
        self._terminated[idx] = False
        self._truncated[idx] = False

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        eng = self.engine
        acts: dict[str, np.ndarray] = {
            kind: np.empty((self.B, eng.counts[kind], eng.action_sizes[kind])) for kind in eng.kinds
        }
        for g, (kind, rows) in self._groups.items():
            a = tensordict.get((g, "action")).detach()
            a = a.cpu().numpy() if a.device.type != "cpu" else a.numpy()
            if not np.isfinite(a).all():
                b, i = (int(q) for q in np.argwhere(~np.isfinite(a))[0][:2])
                raise ValueError(
                    f"FormationTorchRLEnv: action ({g!r}, 'action') of "
                    f"formation {b}, agent {self.group_map[g][i]!r} is not "
                    f"finite: {a[b, i].tolist()}"
                )
            acts[kind][:, rows] = a
        res: StepResult = eng.step(acts)
        self._obs = eng.observe()
        if self.return_state:
            self._state = eng.state()
        self._terminated = np.asarray(res.terminated, dtype=bool)
        self._truncated = np.asarray(res.truncated, dtype=bool)
        diag = res.diagnostics()
        return self._output(res.terms, res.rewards, diag)

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(num_envs={self.B}, groups={list(self.group_map)}, "
            f"batch_size={self.batch_size}, device={self.device})"
        )
