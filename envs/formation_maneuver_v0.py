r"""``formation_maneuver_v0``: formation maneuvers by the complex Laplacian, as a PettingZoo env.

A formation of n agents (leaders first) keeps the complex constraints of Fang & Xie,
"Distributed Formation Maneuver Control Using Complex Laplacian": each follower i holds
``w_ij (p_j - p_i) + w_ik (p_k - p_i) = 0`` with constant weights (eq. weight), so the
followers are determined by the leaders, ``p_F* = -W_ff^{-1} W_fl p_L`` (eq. pro), and the
leaders steer the whole formation by translation, scaling, rotation and shape,
``p*(t) = beta + h e^{i theta} s`` (eq. ti). Leaders and followers are each either
scripted by the paper's laws or controlled from outside (an RL policy or one of the
baselines of :mod:`cplx_marl.baselines`). The math is the core's; this env only wires it.

Quick start::

    from cplx_marl.envs import formation_maneuver_v0
    from cplx_marl.baselines import make_baseline_policies

    env = formation_maneuver_v0.parallel_env(task="passage", render_mode="rgb_array")
    obs, infos = env.reset(seed=0)
    policies = make_baseline_policies(env)       # or {agent: trained SB3 model}
    while env.agents:
        actions = {a: policies[a].predict(obs[a])[0] for a in env.agents}
        obs, rewards, terminations, truncations, infos = env.step(actions)
    frame = env.render()                          # (H, W, 3) uint8

Also ``formation_maneuver_v0.env()`` (AEC, via ``parallel_to_aec``), ``raw_env()`` (the
unwrapped ``ParallelEnv``), and after ``import cplx_marl.envs``:
``pettingzoo.make("parallel" | "aec", "cplx_marl/formation_maneuver-v0", **kwargs)``.
:class:`cplx_marl.envs.wrappers.LeaderGroupEnv` is a single-agent Gymnasium view in which
one policy drives the whole leader group (joint action).

Vector envs: the env is the B = 1 view of a batched engine
(:class:`cplx_marl.envs.batched.FormationBatch`) that steps B formations in one vectorised
call. :func:`cplx_marl.envs.vector.make_sb3_vec_env` exposes it as a Stable-Baselines3
``VecEnv`` over the (formation, agent) pairs of one group (parameter sharing with SB3
unchanged; auto-reset, ``terminal_observation``, ``TimeLimit.truncated`` and Monitor-style
``episode`` infos), :func:`cplx_marl.envs.vector.make_gym_vector_env` as a Gymnasium
``VectorEnv`` for a joint leader policy. Same seeds and actions give the same trajectories
as this env.

Agents
------
===========================  ====================================================  ======
agents                       when                                                  action
===========================  ====================================================  ======
``leader_0 .. leader_{m-1}``  ``leaders="agents"``, ``leader_action="velocity"``   d
``commander_0``              ``leaders="agents"``, ``leader_action="maneuver"``    d+2 (+m d)
``follower_0 .. ``           ``followers="agents"``; follower g is agent m + g      d
===========================  ====================================================  ======

Groups that are not agents are moved by the core: scripted leaders follow the task's
reference with the exact flow of eq. (vi2); analytical followers use ``follower_law``
ff1 (eq. ff1, exact step) or ff3 (eq. ff3, the chattering-free backward-Euler step of the
Filippov inclusion), or one of the real-Laplacian baselines (next section).
``leaders="scripted", followers="analytical"`` is rejected: that run is ``cplx-marl
simulate``.

Real-Laplacian follower laws
----------------------------
To measure the paper's comparison in the same tasks, ``follower_law`` also takes the two
real-Laplacian families of :mod:`cplx_marl.affine`, each on its own minimal graph built
once from the scenario's nominal positions and leader set (:mod:`cplx_marl.affine.graphs`;
the scenario's ``neighbors`` are the complex Laplacian's and are not used):

==================  =========================================================================
value               law (gain ``k = follower_gain``)
==================  =========================================================================
``barycentric_ff``  Han et al., barycentric coordinates with neighbour-velocity feed-forward:
                    ``v_i = sum_j a_ij v_j - k (p_i - sum_j a_ij p_j)``; default k = alpha_1
``barycentric``     the same without velocities, ``v_i = -k (p_i - sum_j a_ij p_j)``
``stress_ff``       Zhao 2018, equilibrium stress omega with neighbour velocities:
                    ``v_i = -(1/gamma_i) sum_j omega_ij (k (p_i - p_j) - v_j)``; default
                    k = alpha_1
``stress``          the same without velocities, ``v_i = -k sum_j omega_ij (p_i - p_j)``
==================  =========================================================================

What they need: each barycentric follower d + 1 neighbours (3 in 2-D, 4 in 3-D) that are not
collinear (coplanar) in the nominal shape; the stress laws an edge set carrying a positive
semidefinite stress of rank n - d - 1 with Omega_ff > 0 (usually d + 1 or more neighbours per
follower); both need leaders that affinely span R^d (at least d + 1 leaders, not collinear /
coplanar), and both keep the followers inside the leaders' affine hull. A scenario a method
cannot use raises a ``ConfigError`` quoting the core's reason, e.g. ``paper_3d`` (3 leaders
span only a plane in R^3). The ``_ff`` laws make the follower error decay as
``exp(-k t)`` whatever the leaders do; the relative ones lag moving leaders (by about
``(k L_ff)^{-1} X v_L``) and settle at the rate ``k Re lambda_min(L_ff)`` once they stop;
their default gain is ``k = 10 / max|eig(L_ff)|`` (bandwidth 10 1/s, the normalisation of
``cplx-marl compare-laws``): raise ``follower_gain`` for tighter tracking. Analytical
followers take the core's exact step (:class:`cplx_marl.affine.AffineFollowerController`).

With these laws the follower targets, hence e_F in the rewards and infos (``tracking``,
``formation``) and the followers' entries of the state's ``reference_targets`` and of the
rendered targets, are the method's own, ``p_F* = X p_L`` (X = -L_ff^{-1} L_fl): they
equal the complex Laplacian's under similarities of the nominal shape and differ under other
leader motions (e.g. the shape change of ``paper_2d``). The default ``max_follower_speed``
uses the method's xi = max|X_ij|. Follower *agents* under a real-Laplacian law observe that
law's information (table below) instead of the complex-graph blocks; the baselines
:class:`~cplx_marl.baselines.BarycentricFollowerPolicy` and
:class:`~cplx_marl.baselines.StressFollowerPolicy` act on it. Configurations with ``ff1`` /
``ff3`` are unchanged.

Actions
-------
Box([-1, 1]^k, float32); out-of-box values are clipped, NaN/inf raise. Velocity actions
are ``v = max_speed * a`` per axis, held for the step (``p += dt v``; ``d`` = 2 or 3).
The commander's action sets rates for one step: ``d beta/dt = max_leader_speed a[:d]``,
``d ln h/dt = max_scale_rate a[d]``, ``d theta/dt = max_rotation_rate a[d+1]`` and, with
``max_shape_rate > 0``, each leader's shape offset ``d delta_i/dt = max_shape_rate a[...]``
(s_L = s_L0 + delta). The leaders then track ``p_L* = beta + h e^{i theta} s_L`` (eq. pro;
in 3-D ``tau_L* = beta_tau + h s_tau``, eq. ti1) by eq. (vi2). Agent actions are capped by
the box; analytical followers are not capped (the laws' own speeds, e.g. alpha_2 F(zeta)).

Observations (float32, local; d = 2 or 3)
----------------------------------------
Leader (velocity mode), what Assumption lle1 lets a leader know:

========================================  ====  ==============================================
block                                     size  meaning
========================================  ====  ==============================================
position                                  d     own position p_i (measured)
nominal_offset                            d     r_i - centroid(r), constant (identifies i)
time                                      1     t in seconds (the leader's clock)
track: target_minus_position              d     p_i*(t) - p_i, eq. (pro)
track: target_velocity                    d     dp_i*/dt
passage: to_start, to_gap_center, to_goal 3d    mission points minus p_i (gap centre z:
                                                the window's centre height, if any)
passage: gap_width, thickness, goal_r     3     mission constants
========================================  ====  ==============================================

Follower, what eqs. (ff1) and (ff3) use (information model: docs/paper-notes.md#ff3-messages):

=======================================  =========  ==========================================
block                                    size       meaning
=======================================  =========  ==========================================
neighbor_j_minus_self, _k_minus_self     2d         p_j - p_i, p_k - p_i (measured)
weights                                  4 (3-D 6)  Re, Im of w_ij, w_ik (eq. weight); 3-D adds
                                                    the real height weights
neighbor_j_velocity, _k_velocity         2d         neighbours' velocity over the last step
                                                    (eq. ff1; zero after reset)
messages                                 R (2|3)    gamma_gil of eq. (disj) from each follower
                                                    g reading i (planar Re, Im [, height])
message_mask                             R          1 for a real message, 0 for padding
=======================================  =========  ==========================================

R = the largest number of followers reading one follower (1 for the paper's graph). Their
sum with gamma_ijk is ``-zeta_i`` (eq. ff4), which the tests check against the core; the
slots are the core's (:func:`cplx_marl.dynamics.ff3_message_table`).

Follower with ``observation_layout="general"`` (planar only; the same size on every
formation, K = ``max_readers``; L = the nominal size max_i |r_i - mean r|;
:mod:`~cplx_marl.envs.follower_general`):

=======================================  =========  ==========================================
block                                    size       meaning
=======================================  =========  ==========================================
neighbor_j_minus_self, _k_minus_self     4          (p_j - p_i) / L, (p_k - p_i) / L (measured)
weights                                  4          L w_ij, L w_ik (eq. weight), Re and Im
neighbor_j_velocity, _k_velocity         4          v_j / L, v_k / L (eq. ff1)
ff1_term                                 2          [w_ij (p_j - p_i) + w_ik (p_k - p_i)] /
                                                    (w_ij + w_ik) / L, the position part of
                                                    eq. (ff1)
messages                                 2 K        L gamma_gil (eq. disj), zero in empty slots
message_mask                             K          1 for a used slot
message_sum                              2          L (gamma_ijk + sum_g gamma_gil) = -L zeta_i
link_age (``link_age=True``)             2          age of the held packet from j and from k,
                                                    in seconds: the delay plus the steps it
                                                    was held after losses; 0 without either
nearby (``follower_sensing`` = k > 0)    5 k        per sensed agent, nearest first within
                                                    ``follower_sensing_radius``: (p_a - p_i) /
                                                    r_s, (v_a - v_i) dt / r_s, 1; empty slots 0
own_velocity (k > 0)                     2          v_i dt / r_s
sensing_scale (k > 0)                    1          r_s / (dt max_follower_speed)
=======================================  =========  ==========================================

r_s = ``safety_radius``. The last three blocks are an on-board range sensor, not messages:
delays and message loss do not apply to them (docs/learned-followers.md, "Collisions on
large formations").

Follower under a real-Laplacian ``follower_law`` (K = the largest number of neighbours of
one follower in that method's graph: d + 1 for barycentric; padded slots are zero):

=======================================  =========  ==========================================
block                                    size       meaning
=======================================  =========  ==========================================
neighbors_minus_self                     K d        p_j - p_i per neighbour slot (measured)
neighbor_weights                         K          c_ij: barycentric a_ij or stress omega_ij
neighbor_velocities (``_ff`` laws only)  K d        neighbours' velocity over the last step
neighbor_mask                            K          1 for a real neighbour, 0 for padding
=======================================  =========  ==========================================

The law's residual is ``eps_i = -sum_j c_ij (p_j - p_i)``. Sizes for ``paper_2d``: 18
(``_ff``) / 12 with the barycentric and with the stress graph (K = 3).

Commander: beta (d), ln h (1), cos/sin theta (2), time (1), leaders' position minus their
commanded target (m d), [shape offsets (m d)], then for ``track`` the scenario maneuver's
reference relative to the commander's parameters and its rates (2d + 4), for ``passage``
the mission relative to beta (3d + 3).

``state()`` / ``state_space``: all positions, the task's reference p*(t), all velocities over
the last step (3 n d), t, and in ``passage`` the mission (3d + 3). Sizes for the paper's
2-D example (m = 3, n = 6): leader 9 (track) / 14 (passage), follower 15, commander 20 /
21, state 37 / 46; 3-D: leader 13 / 19, follower 22.

Rewards
-------
Each weighted term is reported in ``infos[agent]["reward_<term>"]`` every step; the reward
is their sum. ``infos`` also hold ``t``, ``min_pairwise_distance``, ``collision`` (any agent
within ``safety_radius`` of another, or, in passage, within ``safety_radius / 2`` of a wall)
and in passage ``success``.

==========  ========  ===========================================================  =========
term        task      value per step (agent a)                                     weight
==========  ========  ===========================================================  =========
tracking    track     leader: -|p_i - p_i*(t)| (eq. pro); follower: -|e_F,i|        1.0
                      (eq. eff1, objective obj2; real-Laplacian laws: against
                      X p_L); commander: mean over all agents
residual    track     follower: -|w_ij (p_j - p_i) + w_ik (p_k - p_i)| / |w_ij +     0
                      w_ik| (eq. ff1's position term, the agent's own constraint;
                      0 for all exactly when e_F = 0); the key only with weight > 0
progress    passage   Phi(c_t+1) - Phi(c_t), Phi = -path length of the centroid     1.0
                      to the goal via the gap centre (shared)
formation   passage   -(mean |e_F| + RMS leader distance from a copy a s_L + b)     0.2
collision   both      -1 if the agent collides (commander: - fraction of agents)    10.0
effort      both      -|a|^2 (normalised action)                                    0.01
success     passage   1 on the step the centroid enters the goal region (shared)    10.0
==========  ========  ===========================================================  =========

Tasks
-----
``track``
    Follow the scenario's maneuver p*(t) (eq. ti / ti1). Truncates after
    ``duration / dt`` steps.
``passage``
    Two walls leave a gap of width ``gap_width`` (default 0.6 of the formation's narrowest
    width) 3 R ahead of the start (R = largest distance of an agent from the centroid);
    the goal region (radius R / 2) lies 3 R behind the walls. Start, gap and goal get
    random lateral offsets in ``[-start_spread, start_spread]``. Success (centroid in the
    goal region) terminates; ``max_cycles`` (default twice the scripted plan) truncates.
    The scripted reference (scripted leaders, the baselines) translates to the gap while
    shrinking to fit, passes, and expands at the goal
    (:meth:`~cplx_marl.envs.tasks.PassageTask.plan`). In 3-D the walls are infinite along
    z unless ``window_height`` is given: the wall is then closed above and below the gap
    except for a window of that height (a gap of ``gap_width`` x ``window_height``) whose
    centre height is drawn like the gap's lateral offset; the plan also climbs or descends
    to it and shrinks to fit both (docs/passage.md).

Arguments
---------
All keyword arguments are fields of :class:`~cplx_marl.envs.config.FormationManeuverConfig`
(unknown names and bad values raise a ``ValueError`` naming the argument):
``scenario`` ("paper_2d", "paper_3d" or a TOML path), ``task`` ("track" | "passage"),
``leaders`` ("agents" | "scripted"), ``leader_action`` ("velocity" | "maneuver"),
``followers`` ("analytical" | "agents"), ``follower_law`` ("ff1" | "ff3" | "barycentric_ff"
| "barycentric" | "stress_ff" | "stress"; default the scenario's ff1/ff3), ``follower_gain``
(alpha_1, alpha_2 or the real-Laplacian k; default the scenario's, see above), ``dt``
(default the scenario's), ``substeps`` (1), ``max_cycles``, ``max_leader_speed`` (default
1.25 (delta + sqrt 2), delta the scenario's peak target speed, eq. bd),
``max_follower_speed`` (default 2 xi m max_leader_speed, xi of the follower law's X),
``max_scale_rate`` (0.5 1/s),
``max_rotation_rate`` (0.5 rad/s), ``max_shape_rate`` (0: no shape actions),
``scale_bounds`` ((0.2, 3)), ``initial_noise`` (0.1: std of the Gaussian perturbation of
each initial coordinate), ``start_spread`` (R / 2), ``goal_offset`` (None: the goal's y
drawn on its own; a range ``(lo, hi)``: gap_y + U(lo, hi), passage only),
``observation_noise`` (0: std on the measured blocks), ``safety_radius`` (1/4 of the
nominal minimum distance; in track at most half the closest approach of the maneuver's
targets), ``gap_width``, ``window_height``
(None: walls infinite along z; a height > 0 or "auto" = max(0.6 x the nominal z extent,
the height the gap's shrink needs); 3-D passage only), ``terminate_on_collision`` (False),
``reward_weights`` (mapping term -> weight),
``render_mode`` (None | "rgb_array" | "human"), ``observation_layout`` ("default" |
"general": the follower observation of :mod:`~cplx_marl.envs.follower_general`, 16 + 3 K
entries on every planar formation, lengths scaled by the nominal size; eqs. ff1, disj),
``max_readers`` (K = 4: message slots of the general layout; a follower with more readers
is an error naming it), ``follower_sensing`` (k = 0: the general layout's sensing block of
the k nearest agents; 0 leaves it out), ``follower_sensing_radius`` (default 4
``safety_radius``; only with k > 0) and ``link_age`` (False: the general layout's block of
packet ages, what a law needs to predict its neighbours over them; eq. ff1 does not read
it).

Perturbations (docs/env-perturbations.md; the semantics of the core's per-agent simulator,
:mod:`cplx_marl.perturb`; every one at its default leaves the env identical, bit for bit):

===================  =======================  ====================================================
argument             default (level 0)        effect
===================  =======================  ====================================================
``delay_steps``      0                        follower agents' neighbour packets are k steps old:
                                              ``p_j(t-k) - p_i(t)``, ``v_j(t-k)``, the eq. (disj)
                                              messages of the positions at t-k; the initial state
                                              until k steps exist (0..10000; or ``[lo, hi]``:
                                              k drawn per episode)
``message_dropout``  0.0                      each (follower, link) packet lost with probability q
                                              per step (own seeded stream); the follower holds the
                                              last one ([0, 1); or ``[lo, hi]``: q drawn
                                              uniformly per episode)
``max_accel``        inf                      velocity-commanded agents (leader agents with
                                              ``leader_action="velocity"``, follower agents):
                                              ``|dv| <= max_accel dt`` per step, or ``|a| <=
                                              max_accel`` (double integrator)
``dynamics``         ``"single_integrator"``  or ``"double_integrator"``: ``a = k_v (v_cmd - v)``,
                                              semi-implicit Euler; velocity state 0 at reset
``velocity_gain``    None (k_v = 20 1/s)      k_v of the double integrator; ``k_v dt <= 2``
``failures``         0                        follower agents that fail per episode (0..n_f),
                                              drawn at reset on a seeded stream of their own
``failure_window``   (0.2, 0.6)               failure steps drawn in [lo, hi] x max_cycles
``repair``           False                    re-wire the failed agents' readers (core's repair)
===================  =======================  ====================================================

Failures (``failures > 0``): from its failure step on, a failed follower does not move
(velocity 0, its action ignored) and sends nothing: its readers hold its last packet (its
frozen position, its last velocity). It is terminated at that step (with its last
observation, reward and info, ``infos["failed"] = True``) and leaves ``env.agents``; an
action for it afterwards is an error naming it. The episode goes on for the others. With
``repair=True`` the core's :func:`cplx_marl.repair.repair` re-wires, at the failure step,
the followers that read it among the live agents: they observe their new neighbours and
weights (eq. weight), and e_F in the rewards is measured against the repaired targets
``-W_ff^-1 W_fl p_L`` on the live agents; if no repair exists the episode is truncated with
``infos["repair_failed"] = True``. PettingZoo env only (the vector envs refuse
``failures > 0``); details in docs/env-perturbations.md and
:mod:`cplx_marl.envs.failures`.

``delay_steps`` and ``message_dropout`` need follower agents under ff1/ff3 (the default or
the general layout); a perturbation that cannot apply to a configuration is an error naming
it.

Rendering: leaders blue, followers red, targets faded, sensing edges grey, walls black,
goal green; 3-D shows the x-y projection beside the x-z side view (with a window: the
lintel and sill grey in x-y, the wall's section through the window in x-z). ``human`` opens a
matplotlib window when a display exists and otherwise draws off-screen (one warning).

Random formations
-----------------
``scenario`` may be a file with a ``[formation.random]`` table (docs/scenario-format.md,
section "Random formations"): :func:`parallel_env` then returns a
:class:`~cplx_marl.envs.random_formation.RandomFormationEnv`, which at every
``reset(seed=s)`` draws formation s with :func:`cplx_marl.sampler.sample_scenario` and runs
this env on it (same seed, same formation and trajectory), and
:func:`cplx_marl.envs.vector.make_sb3_vec_env` a vector env whose formations are redrawn at
each episode end. Follower agents need ``observation_layout="general"``; with
``follower_speed_per_size`` in the file, ``max_follower_speed`` is that times the draw's
nominal size R; ``possible_agents`` are the largest draw's, ``agents`` the drawn subset.
Every rule is in :mod:`cplx_marl.envs.random_formation`. ``raw_env`` and ``env`` take fixed
scenarios only (one draw is ``scenario="file.toml#seed=S"``).

Version history
---------------
* v0: initial release (tasks track and passage, velocity and maneuver leader actions, ff1/ff3
  followers, 2-D and 3-D). Later additions that leave every existing configuration's spaces,
  rewards and dynamics unchanged: the real-Laplacian ``follower_law`` values (new
  configurations only); ``observation_layout="general"`` and ``max_readers`` (the default
  layout and spaces are unchanged); ``window_height`` (3-D passage; default None keeps the
  walls infinite along z, and with a window the observation spaces keep their sizes: the
  gap centre's z carries the window's centre height); ``goal_offset`` (passage; default None
  keeps every draw); the perturbation arguments ``delay_steps``, ``message_dropout``,
  ``max_accel``, ``dynamics``, ``velocity_gain``
  (defaults: the unperturbed env); the failure arguments ``failures``, ``failure_window``,
  ``repair`` (default: no failures, the env unchanged); ``follower_sensing`` and
  ``follower_sensing_radius`` (default 0: the general layout unchanged); ``link_age``
  (default False: the general layout unchanged).
* v1 (:mod:`cplx_marl.envs.formation_maneuver_v1`, a separate env; v0 is unchanged): leader
  observations for cooperation (the other leaders over a communication graph, the k nearest
  agents within a sensing radius with a mask, wall geometry relative to the leader) and the
  ``reward_sharing`` argument (team collision term).
"""

from __future__ import annotations

from typing import Any

from .config import FormationManeuverConfig, RewardWeights
from .formation_maneuver import ActionError, FormationManeuverEnv
from .random_formation import RandomFormationEnv, random_formations_of
from .wrappers import checked_aec

__all__ = [
    "ActionError",
    "FormationManeuverConfig",
    "FormationManeuverEnv",
    "RewardWeights",
    "env",
    "parallel_env",
    "raw_env",
]


def raw_env(**kwargs: Any) -> FormationManeuverEnv:
    """The unwrapped ``ParallelEnv`` (the class :class:`FormationManeuverEnv`), from kwargs."""
    return FormationManeuverEnv(**kwargs)


def parallel_env(**kwargs: Any) -> FormationManeuverEnv | RandomFormationEnv:
    """The ``ParallelEnv``; keyword arguments as in :class:`FormationManeuverConfig`.

    A ``scenario`` file with a ``[formation.random]`` table gives a
    :class:`~cplx_marl.envs.random_formation.RandomFormationEnv`, which draws a new formation
    at every reset (section "Random formations" of this module's docstring).
    """
    config = FormationManeuverConfig.from_kwargs(**kwargs)
    rf = random_formations_of(config)
    if rf is not None:
        return RandomFormationEnv(config, rf)
    return FormationManeuverEnv(config=config)


def env(**kwargs: Any):
    """The AEC version: ``parallel_to_aec`` in PettingZoo's ``OrderEnforcingWrapper``, each
    action checked at the step that gives it (:func:`~cplx_marl.envs.wrappers.checked_aec`)."""
    return checked_aec(raw_env(**kwargs))
