r"""Leader baselines: the paper's leader law (vi2) on the target the leader observes or plans.

* :class:`LeaderTrackingPolicy` (task ``track``): eq. (vi2),
  ``v_i = -tanh(x_i - x_i*) - i tanh(y_i - y_i*) + dp_i*``, from the leader's own observation
  (position, target error, target velocity).
* :class:`PassageLeaderPolicy` (task ``passage``): the same law on the keyframed passage plan
  (:meth:`cplx_marl.envs.tasks.PassageTask.plan`), which the leader rebuilds from the mission
  it observes (start, gap, goal) and follows by its clock.

``LeaderTrackingPolicy.predict`` on a batch ``(b, k)`` is one vectorised call (the law is
elementwise); so is ``PassageLeaderPolicy``'s: row r's plan is built when row r's observed
mission changes (as one formation's policy rebuilds it), and the plans of all rows are
evaluated together (:class:`~cplx_marl.envs.references.PlanStack`).

Both return, by default, the displacement the *exact flow* of eq. (vi2)
(:func:`cplx_marl.dynamics.leader_exact_step`) produces over one env step, divided by dt; as
dt -> 0 this is eq. (vi2) itself, and with it the env reproduces the core simulator to
O(dt^2) per step instead of the O(dt) of the explicit law (``exact=False``).
"""

from __future__ import annotations

import numpy as np

from cplx_marl.dynamics import leader_exact_step, leader_velocity
from cplx_marl.envs.physics import Channels
from cplx_marl.envs.references import PlanStack
from cplx_marl.envs.tasks import PassageGeometry, PassageTask

from .base import BaselinePolicy, blocks


def _vi2_velocity(
    ch: Channels,
    p: np.ndarray,
    target: np.ndarray,
    dtarget: np.ndarray,
    target_next: np.ndarray | None,
    dt: float,
    exact: bool,
) -> np.ndarray:
    """World velocity of one leader (``(d,)`` arrays) under eq. (vi2), per channel."""
    parts = []
    for c_p, c_t, c_dt, c_tn in zip(
        ch.split(p),
        ch.split(target),
        ch.split(dtarget),
        ch.split(target if target_next is None else target_next),
        strict=True,
    ):
        if exact:
            nxt = c_t + dt * c_dt if target_next is None else c_tn
            parts.append((leader_exact_step(c_p, c_t, nxt, dt) - c_p) / dt)
        else:
            parts.append(leader_velocity(c_p, c_t, c_dt))
    return ch.join(parts)


class LeaderTrackingPolicy(BaselinePolicy):
    """Eq. (vi2) for a leader agent of task ``track`` (velocity action mode).

    Parameters
    ----------
    ch : Channels
        The formation's channel split (design-time; 2-D or the 3-D plane).
    layout : list of (name, size)
        The leader observation layout (``env.obs_model.layout("leader")``).
    max_speed, dt : float
        The env's ``max_leader_speed`` and step.
    exact : bool
        Exact one-step flow of (vi2) with the target extrapolated by dp* dt (default), or the
        instantaneous law.
    """

    def __init__(
        self, ch: Channels, layout, max_speed: float, dt: float, exact: bool = True
    ) -> None:
        self.ch, self.max_speed, self.dt, self.exact = ch, float(max_speed), float(dt), exact
        self.b = blocks(layout)

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """Elementwise over the rows (leaders, formations): one vectorised evaluation."""
        b = self.b
        p = obs[:, b["position"]]
        target = p + obs[:, b["target_minus_position"]]
        dtarget = obs[:, b["target_velocity"]]
        return _vi2_velocity(self.ch, p, target, dtarget, None, self.dt, self.exact)


class PassageLeaderPolicy(BaselinePolicy):
    """The scripted passage maneuver for leader ``index``: eq. (vi2) on the keyframed plan.

    The plan (translate to the gap while shrinking to ``h_gap`` and turning to
    ``theta_gap``, pass, expand at the goal) is rebuilt from the mission in the observation
    whenever it changes (a new episode) and evaluated at the observed time. A batch of
    observations ``(b, k)`` (row r: this leader in formation r) keeps one plan per row,
    rebuilt when that row's mission changes, and evaluates all rows in one vectorised pass;
    row r's action equals what :meth:`act` gives formation r's leader.
    """

    def __init__(
        self,
        planner: PassageTask,
        index: int,
        layout,
        max_speed: float,
        dt: float,
        exact: bool = True,
        shared: PlanCache | None = None,
    ) -> None:
        self.index = int(index)
        self.ch = planner.ch
        self.max_speed, self.dt, self.exact = float(max_speed), float(dt), exact
        self.b = blocks(layout)
        self.cache = shared if shared is not None else PlanCache(planner)

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        b = self.b
        p = obs[:, b["position"]]
        mission = np.concatenate(
            [
                p + obs[:, b["to_start"]],
                p + obs[:, b["to_gap_center"]],
                p + obs[:, b["to_goal"]],
                obs[:, b["gap_width_thickness_goal_radius"]],
            ],
            axis=1,
        )
        t = obs[:, b["time"]][:, 0]
        i = self.index
        (tgt, dtgt), (tgt_n, _) = (
            self.cache.leader_targets_batch(mission, t),
            self.cache.leader_targets_batch(mission, t + self.dt),
        )
        return _vi2_velocity(self.ch, p, tgt[:, i], dtgt[:, i], tgt_n[:, i], self.dt, self.exact)

    def act(self, obs: np.ndarray) -> np.ndarray:
        b = self.b
        p = obs[b["position"]]
        mission = np.concatenate(
            [
                p + obs[b["to_start"]],
                p + obs[b["to_gap_center"]],
                p + obs[b["to_goal"]],
                obs[b["gap_width_thickness_goal_radius"]],
            ]
        )
        t = float(obs[self.b["time"]][0])
        i = self.index
        (tgt, dtgt), (tgt_n, _) = (
            self.cache.leader_targets(mission, t),
            self.cache.leader_targets(mission, t + self.dt),
        )
        p = obs[self.b["position"]][None]
        return _vi2_velocity(
            self.ch, p, tgt[i][None], dtgt[i][None], tgt_n[i][None], self.dt, self.exact
        )[0]


class PlanCache:
    """The passage plan for an observed mission, shared by the leaders of one team.

    ``mission`` is ``[start, gap centre, goal, gap width, wall thickness, goal radius]`` as
    the leaders observe it (with a window, the gap centre's z is the window's centre
    height); the plan is rebuilt when it changes (float32 observations are compared at
    1e-3) and its leader targets are remembered for the last few times.
    """

    def __init__(self, planner: PassageTask) -> None:
        self.planner, self.ch = planner, planner.ch
        self._key: bytes | None = None
        self.plan = None
        self._memo: dict[float, tuple[np.ndarray, np.ndarray]] = {}
        # batches: one plan per row, the rows' rounded missions, memo by (version, times)
        self.stack: PlanStack | None = None
        self._keys: np.ndarray | None = None
        self._batch_memo: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}

    def _plan(self, mission: np.ndarray):
        d = self.ch.dim
        start, gap, goal = mission[:d], mission[d : 2 * d], mission[2 * d : 3 * d]
        width, thick, radius = mission[3 * d :]
        # with a window (the planner's own, a design-time constant like h_gap) the gap
        # centre's z is the window's centre height
        window = self.planner.window_height
        geo = PassageGeometry(
            start.astype(float),
            float(gap[1]),
            float(width),
            float(gap[0] - 0.5 * thick),
            float(thick),
            0.0,
            goal.astype(float),
            float(radius),
            window,
            float(gap[2]) if window is not None else 0.0,
        )
        return self.planner.plan(geo)

    def leader_targets_batch(
        self, missions: np.ndarray, t: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """World leader targets and velocities ``(b, m, d)`` of rows with missions ``(b, .)``
        at their times ``t`` ``(b,)``; row r's plan is rebuilt when its mission changes."""
        stack = self.plans(missions)
        memo_key = (stack.version, len(t), t.tobytes())
        hit = self._batch_memo.get(memo_key)
        if hit is None:
            hit = stack.leader_world(np.asarray(t, dtype=float))
            if len(self._batch_memo) > 4:
                self._batch_memo.pop(next(iter(self._batch_memo)))
            self._batch_memo[memo_key] = hit
        return hit

    def plans(self, missions: np.ndarray) -> PlanStack:
        """The plans of rows with observed missions ``(b, .)``, one row each (a row's plan is
        rebuilt when its mission changes)."""
        keys = np.round(missions, 3)
        new = self._keys is None or self._keys.shape != keys.shape
        changed = np.arange(len(keys)) if new else np.flatnonzero((keys != self._keys).any(axis=1))
        if changed.size:
            # rows that now show the same mission share the plan of the first of them, as
            # consecutive rows would share :meth:`leader_targets`' plan
            _, first, inverse = np.unique(
                keys[changed], axis=0, return_index=True, return_inverse=True
            )
            plans = [self._plan(missions[changed[f]]) for f in first]
            rows = [plans[j] for j in inverse.reshape(-1)]
            if new:
                self.stack, self._batch_memo = PlanStack(self.ch, rows), {}
            else:
                for r, plan in zip(changed, rows, strict=True):
                    self.stack.set(int(r), plan)
        self._keys = keys
        return self.stack

    def leader_targets(self, mission: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
        key = np.round(mission, 3).tobytes()
        if key != self._key:
            self.plan, self._key, self._memo = self._plan(mission), key, {}
        hit = self._memo.get(t)
        if hit is None:
            hit = _world_leader(self.ch, self.plan, t)
            if len(self._memo) > 4:
                self._memo.pop(next(iter(self._memo)))
            self._memo[t] = hit
        return hit


def _world_leader(ch: Channels, maneuver, t: float) -> tuple[np.ndarray, np.ndarray]:
    if ch.dim == 2:
        p, dp = maneuver.leader_targets(t)
        return ch.join([p]), ch.join([dp])
    return maneuver.leader_targets(t)
