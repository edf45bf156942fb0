r"""The PettingZoo ``ParallelEnv`` of ``formation_maneuver_v0`` (user docs: that module).

This module owns the API: agents, spaces, action checking, and the per-agent dicts of
observations, rewards and infos. It is the B = 1 view of the batched engine
:class:`~cplx_marl.envs.batched.FormationBatch`, which steps, scores and observes (the vector
envs of :mod:`cplx_marl.envs.vector` are its B > 1 views). The formation math lives in the
core (:mod:`cplx_marl.dynamics`, :mod:`cplx_marl.simulate`), the step in :mod:`.physics`,
the tasks in :mod:`.tasks`, the observation vectors in :mod:`.observations`.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from cplx_marl.errors import FormationError

from .batched import MEASURED, FormationBatch, JointActions
from .config import MAX_CYCLES, ConfigError, FormationManeuverConfig, _integer, check_seed
from .spec import RESOLVED_ATTRIBUTES, resolve, resolved_property

__all__ = ["MEASURED", "REAL_KINDS", "ActionError", "FormationManeuverEnv", "real_action"]


class ActionError(FormationError):
    """A bad action passed to ``step``: the message names the agent and the problem."""


#: numpy dtype kinds accepted as actions: signed and unsigned integers and floats. Complex
#: actions are refused (casting would drop the imaginary part), as are bool, str and object.
REAL_KINDS = frozenset("iuf")


def real_action(act: Any, what: str) -> np.ndarray:
    """``act`` as a float array if it is real-valued numeric, else :class:`ActionError`.

    ``what`` opens the message (e.g. ``"action of agent 'leader_0'"``).
    """
    try:
        arr = np.asarray(act)
    except (TypeError, ValueError):
        raise ActionError(f"{what} is not numeric: {act!r}") from None
    if arr.dtype.kind == "c":
        raise ActionError(
            f"{what} is complex ({arr.dtype}): actions are real, and casting "
            "would drop the imaginary part"
        )
    if arr.dtype.kind not in REAL_KINDS:
        raise ActionError(
            f"{what} is not numeric: {act!r} (dtype {arr.dtype}; actions are real numbers)"
        )
    return arr.astype(float)


class FormationManeuverEnv(ParallelEnv):
    """Leaders and followers of a complex-Laplacian formation, scripted or learned.

    Build with keyword arguments (see :class:`~cplx_marl.envs.config.FormationManeuverConfig`)
    or with ``config=``. The module :mod:`cplx_marl.envs.formation_maneuver_v0` documents the
    agents, spaces and rewards.
    """

    metadata = {
        "name": "formation_maneuver_v0",
        "render_modes": ["rgb_array", "human"],
        "render_fps": 20,
        "is_parallelizable": True,
    }

    def __init__(self, config: FormationManeuverConfig | None = None, **kwargs: Any) -> None:
        if config is not None and kwargs:
            raise ConfigError(
                "formation_maneuver_v0: give either config= or keyword "
                f"arguments, not both (got config and {sorted(kwargs)})"
            )
        if config is not None and not isinstance(config, FormationManeuverConfig):
            raise ConfigError(
                "formation_maneuver_v0: config must be a FormationManeuverConfig, "
                f"got {type(config).__name__}"
            )
        if config is None:
            config = FormationManeuverConfig.from_kwargs(**kwargs)
        self.config = config
        self.render_mode = self.config.render_mode
        self._renderer = None
        self._build()

    # ------------------------------------------------------------------ construction
    def _make_engine(self, resolved) -> FormationBatch:
        """The B = 1 engine this env views (a subclass may use a subclass of the engine)."""
        return FormationBatch(resolved, 1, allow_failures=True)

    def _build(self) -> None:
        eng = self.engine = self._make_engine(resolve(self.config))
        rc = self.resolved = eng.resolved
        self.leader_agents: list[str] = list(rc.leader_agents)
        self.follower_agents: list[str] = list(rc.follower_agents)
        self.possible_agents = rc.possible_agents
        self.agents: list[str] = []
        #: failures: the zero action slots of the failed followers that left ``agents``
        #: (the engine steps every agent; a failed one does not move whatever its action)
        self._dead: dict[str, np.ndarray] = {}
        #: (kind, agents of that kind) in agent order, as the engine's arrays are laid out
        self._groups = [
            (kind, self.leader_agents if kind != "follower" else self.follower_agents)
            for kind in rc.kinds
        ]
        #: the one-block action check (see _check_actions): every agent in group order, the
        #: common action shape and each kind's rows; None if the kinds' action sizes differ
        sizes = {eng.action_sizes[kind] for kind in rc.kinds}
        self._block = None
        if len(sizes) == 1:
            order = [a for _, names in self._groups for a in names]
            rows, lo = [], 0
            for kind, names in self._groups:
                rows.append((kind, lo, lo + len(names)))
                lo += len(names)
            self._block = (order, (sizes.pop(),), rows)
        # StepResult.joint is only trusted from engines whose _score is the base one (a
        # subclass that rewrites rewards or terms gets the kind-by-kind path)
        self._joint_ok = self._block is not None and type(eng)._score is FormationBatch._score

        def box(size: int, bound: float = np.inf) -> spaces.Box:
            return spaces.Box(-bound, bound, shape=(size,), dtype=np.float32)

        self.observation_spaces: dict[str, spaces.Box] = {}
        self.action_spaces: dict[str, spaces.Box] = {}
        for a in self.possible_agents:
            kind = a.split("_")[0]
            self.observation_spaces[a] = box(rc.obs_model.size(kind))
            self.action_spaces[a] = box(rc.action_sizes[kind], 1.0)
        self.state_space = box(rc.obs_model.size("state"))

    @property
    def task(self):
        """The task of the env's formation (its current episode: passage geometry, plan)."""
        return self.engine.task

    # the state of the one formation, as views into the engine's batch
    @property
    def x(self) -> np.ndarray:
        """World positions ``(n, d)`` (leaders first)."""
        return self.engine.x[0]

    @property
    def v(self) -> np.ndarray:
        """Velocities over the last step ``(n, d)``."""
        return self.engine.v[0]

    @property
    def steps(self) -> int:
        return int(self.engine.steps[0])

    @property
    def t(self) -> float:
        return float(self.engine.steps[0] * self.dt)

    @property
    def params(self):
        """The commander's parameters (maneuver action mode; batch of one), else None."""
        return self.engine.params

    def reference_targets(self) -> tuple[np.ndarray, np.ndarray]:
        """The task's reference p*(t), dp*(t) (world ``(n, d)``) at the current time.

        Under a real-Laplacian ``follower_law`` the followers' entries are that method's
        targets ``X p_L*`` and their rates ``X dp_L*``.
        """
        p, dp = self.task.targets_world(self.t)
        return self.engine.with_law_targets(p), self.engine.with_law_targets(dp)

    # ------------------------------------------------------------------ spaces
    def observation_space(self, agent: str) -> spaces.Box:
        try:
            return self.observation_spaces[agent]
        except KeyError:
            raise self._unknown(agent) from None

    def action_space(self, agent: str) -> spaces.Box:
        try:
            return self.action_spaces[agent]
        except KeyError:
            raise self._unknown(agent) from None

    def _unknown(self, agent: object) -> ActionError:
        return ActionError(
            f"unknown agent {agent!r}; this environment's agents are "
            f"{', '.join(self.possible_agents)}"
        )

    # ------------------------------------------------------------------ reset
    def reset(self, seed: int | None = None, options: dict | None = None):
        obs = self.engine.reset(None, [check_seed(seed)])
        self.agents = self.possible_agents[:]
        self._dead = {}
        dmin, collide, success = self.engine.diagnostics()
        diag = {
            "t": self.t,
            "min_pairwise_distance": float(dmin[0]),
            "collision": bool(collide[0].any()),
        }
        if success is not None:
            diag["success"] = bool(success[0])
        diag.update(self._failure_info(None))
        # The same keys as step() infos (reward terms 0 at reset): wrappers such as TorchRL's
        # PettingZooWrapper build their info spec from the reset infos.
        info = {**dict.fromkeys(self.engine.reward_keys, 0.0), **diag}
        return self._obs_dict(obs), {a: dict(info) for a in self.agents}

    # ------------------------------------------------------------------ step
    def step(self, actions: dict[str, Any]):
        if not self.agents:
            if self.engine.resets == 0:
                raise ActionError("step() called before reset(): call reset() first")
            raise ActionError(
                "step() called on a finished episode (all agents are done); call reset() first"
            )
        res = self.engine.step(self._check_actions(actions))
        done, trunc = res.terminated.item(), res.truncated.item()  # B = 1: Python bools
        # every agent's info: its reward terms, then the formation's diagnostics
        diag_keys = ("t", "min_pairwise_distance", "collision")
        diag = [res.t.item(), res.min_pairwise_distance.item(), res.collision.item()]
        if res.success is not None:
            diag_keys += ("success",)
            diag.append(res.success.item())
        rewards, infos = {}, {}
        if res.joint is not None and self._joint_ok:
            # every agent at once, in agent order (the kinds' arrays are views of these)
            total, terms = res.joint
            keys = (*terms, *diag_keys)
            names = self._block[0]
            rewards = dict(zip(names, total.tolist()[0], strict=True))
            cols = [v.tolist()[0] for v in terms.values()]
            cols += [[x] * len(names) for x in diag]
            infos = {
                a: dict(zip(keys, vals, strict=True))
                for a, vals in zip(names, zip(*cols, strict=True), strict=True)
            }
        else:
            for kind, names in self._groups:
                terms = res.terms[kind]
                keys = (*terms, *diag_keys)
                rewards.update(zip(names, res.rewards[kind].tolist()[0], strict=True))
                cols = [v.tolist()[0] for v in terms.values()]
                for a, *vals in zip(names, *cols, strict=True):
                    infos[a] = dict(zip(keys, vals + diag, strict=True))
        terminations = dict.fromkeys(self.agents, done)
        truncations = dict.fromkeys(self.agents, trunc)
        obs = self._obs_dict(self.engine.observe())
        if res.failed is not None:
            return self._with_failures(res, obs, rewards, terminations, truncations, infos)
        if done or trunc:
            self.agents = []
        return obs, rewards, terminations, truncations, infos

    def _failure_info(self, res) -> dict[str, bool]:
        """``failures > 0``: the info keys of every agent, ``failed`` (the agent failed in
        this step) and, with ``repair``, ``repair_failed`` (no repair exists: truncated)."""
        if self.engine.failures is None:
            return {}
        out = {"failed": False}
        if self.engine.failures.repair:
            out["repair_failed"] = bool(res is not None and res.repair_failed[0])
        return out

    def _with_failures(self, res, obs, rewards, terminations, truncations, infos):
        """``step``'s dicts under ``failures > 0``: a follower failing in this step is
        terminated with its last obs, reward and info, and leaves ``agents``; the followers
        that failed before have no entries (PettingZoo's convention for done agents)."""
        live = self.agents
        extra = self._failure_info(res)
        out = [{a: d[a] for a in live} for d in (obs, rewards, infos)]
        for a in live:
            out[2][a].update(extra)
        for g in np.flatnonzero(res.failed[0]).tolist():
            a = self.follower_agents[g]
            terminations[a] = True
            out[2][a]["failed"] = True
            self._dead[a] = np.zeros(self.action_spaces[a].shape)
        if res.terminated[0] or res.truncated[0]:
            self.agents = []
        else:
            self.agents = [a for a in live if not terminations[a]]
        return out[0], out[1], terminations, truncations, out[2]

    def _obs_dict(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        out: dict[str, np.ndarray] = {}
        for kind, names in self._groups:
            out.update(zip(names, obs[kind][0], strict=True))
        return out

    def _check_actions(self, actions: dict[str, Any]) -> dict[str, np.ndarray]:
        """Validate the action dict; returns the engine's ``{kind: (1, count, size)}`` arrays."""
        if not isinstance(actions, dict):
            raise ActionError(
                f"actions must be a dict agent -> action, got {type(actions).__name__}"
            )
        if self._dead:  # failed followers: no action of theirs; the engine gets zeros
            for a in actions:
                if a in self._dead:
                    raise ActionError(
                        f"agent {a!r} got an action but is not live (it failed; done agents "
                        "take no actions)"
                    )
            actions = {**self._dead, **actions}
        n_live = len(self.agents) + len(self._dead)
        if self._block is not None and len(actions) == len(self._block[0]) == n_live:
            block = self._one_block(actions)  # all agents' keys present: no unknown ones
            if block is not None:
                return block
        if len(actions) != n_live or any(a not in self.action_spaces for a in actions):
            live = set(self.agents).union(self._dead)
            for a in actions:
                if a not in self.action_spaces:
                    raise self._unknown(a)
                if a not in live:
                    raise ActionError(
                        f"agent {a!r} got an action but is not live (done agents take no actions)"
                    )
        out = {}
        for kind, names in self._groups:
            size = self.engine.action_sizes[kind]
            try:  # fast path: every action a real array of the right shape
                items = [actions[a] for a in names]
                ok = all(isinstance(x, np.ndarray) and x.dtype.kind in REAL_KINDS for x in items)
                if ok:
                    block = np.asarray(items)
                    ok = block.shape == (len(names), size)
            except (KeyError, TypeError, ValueError):
                ok = False
            block = block.astype(float) if ok else self._check_slowly(actions, names)
            if not np.isfinite(block).all():
                i = int(np.argwhere(~np.isfinite(block))[0][0])
                raise ActionError(
                    f"action of agent {names[i]!r} is not finite: "
                    f"{block[i].tolist()} (NaN or infinite entries)"
                )
            out[kind] = block[None]
        return out

    def _one_block(self, actions: dict[str, Any]) -> dict[str, np.ndarray] | None:
        """The common case of :meth:`_check_actions` in one pass: every live agent's action a
        real numpy array of its space's shape. Returns the engine's arrays (views of one
        float block), or None to let the kind-by-kind checks name the problem."""
        order, shape, rows = self._block
        try:
            items = [actions[a] for a in order]
            for dt in {x.dtype for x in items}:  # AttributeError: a list, a tensor, ...
                if dt.kind not in REAL_KINDS:
                    return None
            block = np.array(items, dtype=float)  # ValueError: shapes differ
        except (KeyError, AttributeError, TypeError, ValueError):
            return None
        if block.shape != (len(order), *shape):
            return None
        block = block[None]
        if not np.logical_and.reduce(np.isfinite(block), axis=None):  # .all() without its hop
            i = int(np.argwhere(~np.isfinite(block[0]))[0][0])
            raise ActionError(
                f"action of agent {order[i]!r} is not finite: "
                f"{block[0, i].tolist()} (NaN or infinite entries)"
            )
        out = JointActions()
        for kind, lo, hi in rows:
            out[kind] = block[:, lo:hi]
        out.joint = block  # the engine may clip this fresh block in place
        out.kind_views = not self._joint_ok  # step() reads StepResult.joint when it can
        return out

    def _check_slowly(self, actions: dict[str, Any], names: list[str]) -> np.ndarray:
        """Agent by agent, to name the first agent whose action is missing or malformed."""
        rows = []
        for a in names:
            act = actions.get(a)
            if act is None:
                raise ActionError(
                    f"missing action for live agent {a!r}: every agent in "
                    f"env.agents needs an action ({len(self.agents)} agents)"
                )
            rows.append(self._as_action(a, act))
        return np.stack(rows)

    def _as_action(self, agent: str, act: Any) -> np.ndarray:
        """One agent's action as a float array of its space's shape, or ActionError."""
        arr = real_action(act, f"action of agent {agent!r}")
        if arr.shape != self.action_spaces[agent].shape:
            raise ActionError(
                f"action of agent {agent!r} has shape {arr.shape}, expected "
                f"{self.action_spaces[agent].shape}"
            )
        return arr

    def check_action(self, agent: str, action: Any) -> np.ndarray:
        """Validate one live agent's action (the AEC env checks each action as it is given).

        Returns it as a float array; raises :class:`ActionError` naming the agent if the agent
        is unknown or not live, or the action is not a finite real array of its shape.
        """
        if agent not in self.action_spaces:
            raise self._unknown(agent)
        if agent not in self.agents:
            raise ActionError(
                f"agent {agent!r} got an action but is not live (done agents take no actions)"
            )
        if action is None:
            raise ActionError(f"missing action for live agent {agent!r}")
        arr = self._as_action(agent, action)
        if not np.isfinite(arr).all():
            raise ActionError(
                f"action of agent {agent!r} is not finite: {arr.tolist()} (NaN or infinite entries)"
            )
        return arr

    def state(self) -> np.ndarray:
        return self.engine.state()[0]

    # ------------------------------------------------------------------ rendering
    def render(self):
        if self.render_mode is None:
            import warnings

            warnings.warn(
                "formation_maneuver_v0: render() called without render_mode; pass "
                "render_mode='rgb_array' or 'human'",
                stacklevel=2,
            )
            return None
        if self._renderer is None:
            from .rendering import Renderer

            self._renderer = Renderer(self, human=self.render_mode == "human")
        frame = self._renderer.draw(self)
        return frame if self.render_mode == "rgb_array" else None

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_renderer"] = None  # matplotlib figures are rebuilt on the next render()
        return state


# env.dt, env.safety_radius, env.follower_law, ... read the resolved config (one source)
for _name in RESOLVED_ATTRIBUTES:
    setattr(FormationManeuverEnv, _name, resolved_property(_name))
del _name


def _set_max_cycles(self: FormationManeuverEnv, value: int) -> None:
    """``env.max_cycles = k`` (PettingZoo's API test sets it): validated, and applied."""
    value = _integer("max_cycles", value, low=1, high=MAX_CYCLES)
    self.resolved = dataclasses.replace(self.resolved, max_cycles=value)
    self.engine.resolved = self.resolved


FormationManeuverEnv.max_cycles = FormationManeuverEnv.max_cycles.setter(_set_max_cycles)
