r"""Load a trained run, a model file or a baseline by name as ``{agent: policy}``.

Every policy here has the call shape of SB3's ``predict`` on one agent's observation, so a
trained model and an analytical baseline go through the same episode loop
(:func:`cplx_marl.baselines.run_episode`):

* :class:`TrainedPolicy` -- an SB3 model plus the ``VecNormalize`` observation statistics it
  was trained with (applied before ``predict``); shared by all agents of its group.
* :class:`JointMember` -- one leader's slice of a joint-group policy; the joint action is
  computed once per step from all leaders' observations (read from :class:`ObservationTap`).
* baselines by name (:data:`BASELINES`): ``"scripted"`` (the paper's leader law on the task's
  plan, or the reference-tracking commander), ``"scripted-fast"`` (the same on the passage
  plan moving at the full leader speed instead of half of it: the fast teacher of
  ``TrainConfig.teacher_plan_speed = 1``) and ``"ff1"`` / ``"ff3"`` / ``"ff3-bl"``
  (per-agent follower laws eq. ff1 / ff3; ``ff3-bl`` with the boundary layer
  ``eps = alpha_2 dt lambda_max(D_ff)`` of :func:`cplx_marl.perturb.boundary_layer_width`);
  ``ff1-dc``: eq. ff1 with the env's packet delay ``delay_steps`` compensated (each
  neighbour predicted over the delay at its packet's velocity; ff1 itself without a delay);
  ``ff1-age``: eq. ff1 with each neighbour predicted over its held packet's age (an env with
  ``link_age``; under a pure delay it is ``ff1-dc``, and it also covers lost packets).
"""

from __future__ import annotations

import dataclasses
import json
import pickle
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pettingzoo.utils import BaseParallelWrapper

from cplx_marl.errors import FormationError

from .config import TrainConfig

#: Baseline policies by name (see module docstring).
BASELINES = ("scripted", "scripted-fast", "ff1", "ff1-dc", "ff1-age", "ff3", "ff3-bl")


class ModelEnvMismatchError(FormationError):
    """A trained model attached to an env whose observation or action space differs.

    The message is one line: the model's path, both shapes (the model's and the env's) and
    the likely cause (another formation graph or number of agents, another task, another
    dimension, another group or follower law), found by comparing the env the model was
    trained on with this one.
    """


ModelEnvMismatch = ModelEnvMismatchError  # the short name


class ObservationTap(BaseParallelWrapper):
    """Pass-through ParallelEnv wrapper that keeps the last observations and infos."""

    def __init__(self, env) -> None:
        super().__init__(env)
        self.last_obs: dict[str, np.ndarray] = {}
        self.step_infos: list[dict[str, Any]] = []
        self.steps = 0

    def reset(self, seed=None, options=None):
        self.last_obs, infos = self.env.reset(seed=seed, options=options)
        self.step_infos, self.steps = [], 0
        return self.last_obs, infos

    def step(self, actions):
        obs, rew, term, trunc, infos = self.env.step(actions)
        self.last_obs, self.steps = obs, self.steps + 1
        self.step_infos.append(next(iter(infos.values())) if infos else {})
        return obs, rew, term, trunc, infos


class TrainedPolicy:
    """An SB3 model with its observation normalisation; ``predict`` like SB3's.

    Parameters
    ----------
    model : stable_baselines3 BaseAlgorithm
    obs_rms : RunningMeanStd or None
        ``VecNormalize.obs_rms`` of training (None: no normalisation).
    clip_obs, epsilon : float
        ``VecNormalize``'s clipping and epsilon.
    """

    def __init__(self, model, obs_rms=None, clip_obs: float = 10.0, epsilon: float = 1e-8):
        self.model, self.obs_rms = model, obs_rms
        self.clip_obs, self.epsilon = float(clip_obs), float(epsilon)

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        if self.obs_rms is None:
            return obs
        z = (obs - self.obs_rms.mean) / np.sqrt(self.obs_rms.var + self.epsilon)
        return np.clip(z, -self.clip_obs, self.clip_obs).astype(np.float32)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = self.normalize(np.asarray(observation, dtype=np.float32))
        return self.model.predict(obs, deterministic=deterministic)


class JointMember:
    """Leader ``index``'s part of a joint policy over the group (``LeaderGroupEnv`` layout)."""

    def __init__(
        self,
        policy: TrainedPolicy,
        tap: ObservationTap,
        group: list[str],
        action_sizes: list[int],
        index: int,
    ) -> None:
        self.policy, self.tap, self.group = policy, tap, group
        self.bounds = np.concatenate([[0], np.cumsum(action_sizes)])
        self.index = index
        self._cache: tuple[int, int, np.ndarray] | None = None

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        key = (id(self.tap.last_obs), self.tap.steps)
        if self._cache is None or self._cache[:2] != key:
            joint = np.concatenate([self.tap.last_obs[a] for a in self.group])
            self._cache = (*key, self.policy.predict(joint, deterministic=deterministic)[0])
        lo, hi = self.bounds[self.index], self.bounds[self.index + 1]
        return self._cache[2][lo:hi], None


class SharedStep:
    """One shared policy's actions for every agent of its group in one ``predict`` call.

    ``cplx-marl evaluate`` asks each agent's policy in turn; a 50-agent formation is then 47
    forward passes per step. The first call of a step whose observation is the tap's stacks
    the group's observations of the step into one batch; the others read their rows (the
    same actions: the policy acts on each row alone). Any other call is computed on its own.
    """

    def __init__(self, policy: TrainedPolicy, tap: ObservationTap, group: list[str]) -> None:
        self.policy, self.tap, self.group = policy, tap, group
        self._key: tuple | None = None
        self._actions: dict[str, np.ndarray] = {}

    def action(self, agent: str, observation, deterministic: bool):
        obs = self.tap.last_obs
        if agent not in obs or not np.array_equal(np.asarray(observation), obs[agent]):
            return self.policy.predict(observation, deterministic=deterministic)[0]
        key = (id(obs), self.tap.steps, deterministic)
        if key != self._key:
            live = [a for a in self.group if a in obs]
            batch = np.stack([np.asarray(obs[a], dtype=np.float32) for a in live])
            acts = self.policy.predict(batch, deterministic=deterministic)[0]
            self._actions, self._key = dict(zip(live, acts, strict=True)), key
        return self._actions[agent]


class SharedMember:
    """Agent ``name``'s view of a :class:`SharedStep`: SB3-style ``predict(obs)``."""

    def __init__(self, step: SharedStep, name: str) -> None:
        self.step, self.name = step, name

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return self.step.action(self.name, observation, deterministic), None


@dataclass
class LoadedRun:
    """A trained policy on disk: the model, its normalisation and the training config."""

    policy: TrainedPolicy
    config: TrainConfig
    path: Path

    def policies(self, tap: ObservationTap) -> dict[str, object]:
        """``{agent: policy}`` for the learning group of the env under ``tap``.

        Raises :class:`ModelEnvMismatchError` if the env's agents of the group do not have the
        observation and action shapes the model was trained with.
        """
        env = tap.unwrapped
        from .joint import is_joint

        if is_joint(self.config):  # leaders and followers from the one model
            return joint_policies(self, env, tap)
        group = _group_agents(env, self.config.group)
        if self.config.algo == "mappo":
            from .mappo import MAPPOActor, MAPPOMember

            check_mappo_env(self, env, group)
            actor = MAPPOActor(self.policy.model, self.policy.normalize)
            return {a: MAPPOMember(actor, i) for i, a in enumerate(group)}
        check_model_env(self, env)
        if self.config.sharing == "joint" and len(group) > 1:
            sizes = [env.action_space(a).shape[0] for a in group]
            return {a: JointMember(self.policy, tap, group, sizes, i) for i, a in enumerate(group)}
        if len(group) > 1:
            step = SharedStep(self.policy, tap, group)
            return {a: SharedMember(step, a) for a in group}
        return dict.fromkeys(group, self.policy)


def joint_policies(run, env, tap=None) -> dict[str, object]:
    """``{agent: policy}`` for every leader and follower of ``env`` (a PettingZoo env,
    possibly wrapped) from a loaded joint run; ``ModelEnvMismatchError`` if the env's agents
    do not fit the model. Under an :class:`ObservationTap` ``tap`` the agents' actions of a
    step come from one batched ``predict`` (:class:`~cplx_marl.training.joint.JointStep`)."""
    from .joint import KINDS, JointActor, JointAgentPolicy, JointStep, trained_layout

    env = env.unwrapped
    names = {kind: [a for a in env.possible_agents if a.startswith(kind + "_")] for kind in KINDS}
    model = run.policy.model
    pol = model.policy
    counts = {kind: len(v) for kind, v in names.items()}
    if pol.n_agents != len(KINDS) + sum(counts.values()) or min(counts.values()) == 0:
        raise ModelEnvMismatchError(
            f"{run.path}: the joint model was trained on formations of "
            f"{pol.n_agents - len(KINDS)} agents (leaders and followers), this env has "
            f"{counts['leader']} leader and {counts['follower']} follower agents"
        )
    trained = trained_layout(run.config)
    out = {}
    for kind in KINDS:
        want_obs, want_act = trained[kind]
        for a in names[kind]:
            obs, act = env.observation_space(a).shape, env.action_space(a).shape
            if tuple(obs) != (want_obs,) or tuple(act) != (want_act,):
                raise ModelEnvMismatchError(
                    f"{run.path}: the joint actor was trained on {kind} observations of "
                    f"shape ({want_obs},) and actions of shape ({want_act},), but this env's "
                    f"{a} has observations of shape {obs} and actions of shape {act}; likely "
                    "cause: formation_maneuver_v0 instead of v1 (or other v1 arguments), or "
                    "another formation"
                )
    sizes = {kind: trained[kind][0] for kind in KINDS}
    actor = JointActor(model, counts, sizes, run.policy.normalize)
    agents = {a: (kind, i) for kind in KINDS for i, a in enumerate(names[kind])}
    step = JointStep(actor, tap, agents) if isinstance(tap, ObservationTap) else None
    for a, (kind, i) in agents.items():
        out[a] = JointAgentPolicy(actor, kind, i, trained[kind][1], step, a)
    return out


def check_mappo_env(run, env, group: list[str]) -> None:
    """:class:`~cplx_marl.training.policies.ModelEnvMismatchError` unless every agent of
    ``group`` has the local observation and action shapes ``run``'s MAPPO actor takes."""
    pol = run.policy.model.policy
    env = env.unwrapped
    if len(group) != pol.n_agents:
        raise ModelEnvMismatchError(
            f"{run.path}: the MAPPO model was trained on {pol.n_agents} {run.config.group} "
            f"agents, this env has {len(group)}"
        )
    want_act = tuple(run.policy.model.action_space.shape)
    for a in group:
        obs, act = env.observation_space(a).shape, env.action_space(a).shape
        if obs != (pol.local_dim,) or tuple(act) != want_act:
            raise ModelEnvMismatchError(
                f"{run.path}: the MAPPO actor takes local observations of shape "
                f"({pol.local_dim},) and gives actions of shape {want_act}, but this env's "
                f"{a} has observations of shape {obs} and actions of shape {act}; likely "
                "cause: formation_maneuver_v0 instead of v1 (or other v1 arguments), or "
                "another formation"
            )


def _space_shape(space) -> tuple[int, ...] | None:
    shape = getattr(space, "shape", None)
    return None if shape is None else tuple(int(k) for k in shape)


def check_model_env(run: LoadedRun, env) -> None:
    """Raise :class:`ModelEnvMismatchError` unless ``run``'s model fits the group of ``env``.

    ``env`` is a ``formation_maneuver_v0`` ParallelEnv (possibly wrapped). A shared policy
    must match every agent of the group; a joint one the concatenated observations and
    actions.
    """
    model = getattr(run.policy, "model", None)
    want_obs = _space_shape(getattr(model, "observation_space", None))
    want_act = _space_shape(getattr(model, "action_space", None))
    if want_obs is None or want_act is None:
        return  # not an SB3 model (e.g. a test double): nothing to compare
    env = env.unwrapped
    group = run.config.group
    agents = _group_agents(env, group)
    if not agents:
        raise ModelEnvMismatchError(
            f"{run.path}: the model drives the {group!r} group, but this env has no {group} "
            f"agents (its agents: {', '.join(env.possible_agents) or 'none'}); likely cause: "
            f"another group (the env arguments leaders / leader_action / followers)"
        )
    obs = [_space_shape(env.observation_space(a)) for a in agents]
    act = [_space_shape(env.action_space(a)) for a in agents]
    if run.config.sharing == "joint" and len(agents) > 1:
        obs = [(sum(o[0] for o in obs),)]
        act = [(sum(a[0] for a in act),)]
    bad = [
        i for i, (o, a) in enumerate(zip(obs, act, strict=True)) if o != want_obs or a != want_act
    ]
    if not bad:
        return
    i = bad[0]
    who = agents[i] if len(obs) == len(agents) else f"joint {group} group"
    raise ModelEnvMismatchError(
        f"{run.path}: the model takes observations of shape {want_obs} and gives actions of "
        f"shape {want_act}, but this env's {who} has observations of shape {obs[i]} and "
        f"actions of shape {act[i]}; likely cause: {_likely_cause(run, env)}"
    )


def _likely_cause(run: LoadedRun, env) -> str:
    """What differs between the env the model was trained on and ``env`` (one phrase)."""
    generic = (
        "another formation graph or number of agents, another task, another "
        "dimension or another group than the model was trained on"
    )
    try:
        from cplx_marl.envs.config import FormationManeuverConfig
        from cplx_marl.envs.spec import resolve

        old = resolve(FormationManeuverConfig.from_kwargs(**run.config.env_kwargs()))
    except (FormationError, TypeError, OSError):
        return "; ".join(_layout_causes(run, env)) or generic
    new = env.resolved
    causes = []
    if old.dim != new.dim:
        causes.append(f"another dimension ({old.dim}-D model, {new.dim}-D env)")
    if (old.n, old.m) != (new.n, new.m):
        causes.append(
            f"another number of agents ({old.n} agents with {old.m} leaders in "
            f"training, {new.n} with {new.m} here)"
        )
    elif old.dim == new.dim and not _same_graph(old, new):
        causes.append("another formation graph (the followers' neighbours differ)")
    if old.task_name != new.task_name:
        causes.append(f"another task ({old.task_name!r} in training, {new.task_name!r} here)")
    if old.kinds != new.kinds or (old.dim == new.dim and old.action_sizes != new.action_sizes):
        causes.append(
            f"another group or action mode (agent kinds {list(old.kinds)} in "
            f"training, {list(new.kinds)} here)"
        )
    if old.follower_law != new.follower_law and (
        old.real_law is not None or new.real_law is not None
    ):
        causes.append(
            f"another follower law ({old.follower_law!r} in training, "
            f"{new.follower_law!r} here: its followers observe other neighbours)"
        )
    if old.commander and new.commander and old.shape_actions != new.shape_actions:
        causes.append("max_shape_rate differs (shape actions on or off)")
    causes += _layout_causes(run, env)
    return "; ".join(causes) if causes else generic


#: Env arguments that add or resize blocks of the follower observation.
LAYOUT_OPTIONS = ("observation_layout", "max_readers", "follower_sensing", "link_age")


def _layout_causes(run: LoadedRun, env) -> list[str]:
    """The follower-layout options that differ between the run's env and ``env`` (read from
    the run's arguments: a random-formation run cannot be resolved to one formation)."""
    from cplx_marl.envs.config import FormationManeuverConfig

    kw = run.config.env_kwargs()
    defaults = {f.name: f.default for f in dataclasses.fields(FormationManeuverConfig)}
    out = []
    for name in LAYOUT_OPTIONS:
        a, b = kw.get(name, defaults[name]), getattr(env.resolved.config, name)
        if a != b:
            out.append(f"another {name} ({a!r} in training, {b!r} here)")
    return out


def _same_graph(a, b) -> bool:
    """The scenarios' complex-Laplacian graphs (follower -> its two neighbours) are equal."""
    return np.array_equal(
        np.asarray(a.ch.formations[0].neighbors), np.asarray(b.ch.formations[0].neighbors)
    )


def _group_agents(env, group: str) -> list[str]:
    prefix = {"leader": "leader_", "commander": "commander_", "follower": "follower_"}[group]
    return [a for a in env.possible_agents if a.startswith(prefix)]


def is_baseline(name: str) -> bool:
    return name in BASELINES


def baseline_policies(name: str, tap: ObservationTap) -> dict[str, object]:
    """``{agent: policy}`` of the baseline ``name`` for every agent of the env under ``tap``.

    On a random-formation env (a new formation at every reset) the baseline's gains, weights
    and speeds belong to the drawn formation, so each agent's policy is rebuilt for every
    draw (:class:`PerDrawBaseline`)."""
    from cplx_marl.envs.spec import ResolvedConfig

    env = tap.unwrapped
    if not isinstance(env.resolved, ResolvedConfig) and hasattr(env, "inner"):
        if name not in BASELINES:
            raise ValueError(f"unknown baseline {name!r}; baselines are {', '.join(BASELINES)}")
        draws = _DrawBaselines(name, env)
        return {a: PerDrawBaseline(draws, a) for a in env.possible_agents}
    return _baselines_of(name, env.resolved)


class _DrawBaselines:
    """The baseline policies of a random env's current draw, rebuilt when the draw changes."""

    def __init__(self, name: str, env) -> None:
        self.name, self.env = name, env
        self._rc: Any = None
        self._policies: dict[str, object] = {}

    def policy(self, agent: str):
        rc = self.env.inner.resolved
        if rc is not self._rc:
            self._policies, self._rc = _baselines_of(self.name, rc), rc
        return self._policies[agent]


class PerDrawBaseline:
    """Agent ``agent``'s baseline on the current draw of a random-formation env."""

    def __init__(self, draws: _DrawBaselines, agent: str) -> None:
        self.draws, self.agent = draws, agent

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return self.draws.policy(self.agent).predict(
            observation, state, episode_start, deterministic
        )


def _baselines_of(name: str, rc) -> dict[str, object]:
    """``{agent: policy}`` of the baseline ``name`` on the resolved config ``rc``."""
    from cplx_marl.baselines import make_baseline_policies
    from cplx_marl.baselines.evaluate import complex_gain

    if name.startswith("scripted"):
        if rc.follower_agents:
            raise FormationError(
                f"baseline {name!r} drives leaders; this env's agents are "
                "followers: use 'ff1', 'ff1-dc', 'ff1-age', 'ff3' or 'ff3-bl'"
            )
        if name == "scripted":
            return make_baseline_policies(rc)
        if rc.config.task != "passage":
            raise FormationError(
                f"baseline {name!r} is the passage plan at the full leader speed; this env's "
                f"task is {rc.config.task!r}: use 'scripted'"
            )
        return make_baseline_policies(rc, plan_speed=1.0)
    if name not in BASELINES:
        raise ValueError(f"unknown baseline {name!r}; baselines are {', '.join(BASELINES)}")
    law = "ff3" if name.startswith("ff3") else "ff1"
    if name == "ff1-dc":
        lo, hi = rc.config.delay_range
        if lo != hi:
            raise FormationError(
                f"baseline 'ff1-dc' compensates a known, fixed delay; the env's argument "
                f"'delay_steps' is the range [{lo}, {hi}], drawn per episode"
            )
        k = int(hi)
        return make_baseline_policies(rc, follower_law="ff1", delay_compensation=k)
    if name == "ff1-age":
        if not rc.config.link_age:
            raise FormationError(
                "baseline 'ff1-age' reads the packet ages: the env's argument 'link_age' must "
                "be true (with observation_layout='general')"
            )
        return make_baseline_policies(rc, follower_law="ff1", age_compensation=True)
    bl = 0.0
    if name == "ff3-bl":
        # boundary layer eps = alpha_2 dt lambda_max(D_ff) (cplx_marl.perturb, band in
        # docs/paper-notes.md#boundary-layer); alpha_2 dt in 3-D
        from cplx_marl.formation import Formation
        from cplx_marl.perturb import boundary_layer_width

        formation = rc.scenario.formation
        a2 = complex_gain(rc, "ff3")
        planar = isinstance(formation, Formation) and a2 > 0
        bl = boundary_layer_width(formation, a2, rc.dt) if planar else a2 * rc.dt
    return make_baseline_policies(rc, follower_law=law, boundary_layer=bl)


def model_vecnormalize(model: str | Path) -> Path | None:
    """The ``VecNormalize`` file saved with a model file, if any: a checkpoint's
    ``model_vecnormalize_{steps}_steps.pkl`` beside it, ``best_vecnormalize.pkl`` for
    ``best_model.zip``, else ``vecnormalize.pkl`` (a final model's)."""
    p = Path(model)
    m = re.fullmatch(r"(.*)_(\d+)_steps\.zip", p.name)
    if m:  # a checkpoint's statistics are its own, never the final model's
        cands = [p.with_name(f"{m.group(1)}_vecnormalize_{m.group(2)}_steps.pkl")]
    else:
        stem = p.name.removesuffix(".zip").removesuffix("_model")
        cands = [p.with_name(f"{stem}_vecnormalize.pkl"), p.with_name("vecnormalize.pkl")]
    return next((c for c in cands if c.is_file()), None)


def find_model(path: str | Path, best: bool = True) -> tuple[Path, Path | None, Path]:
    """``(model.zip, vecnormalize.pkl or None, run folder)`` for a run folder or a model file.

    In a run folder, ``best_model.zip`` is preferred (``best=True``), else ``model.zip``. A
    checkpoint in a run's ``checkpoints/`` belongs to the run folder above it.
    """
    p = Path(path)
    if p.is_dir():
        names = (["best_model.zip"] if best else []) + ["model.zip"]
        model = next((p / n for n in names if (p / n).is_file()), None)
        if model is None:
            raise FileNotFoundError(f"{p}: no model.zip or best_model.zip in this run folder")
        run = p
    elif p.is_file() or p.with_suffix(".zip").is_file():
        model = p if p.is_file() else p.with_suffix(".zip")
        run = model.parent
        if run.name == "checkpoints" and not (run / "config.json").is_file():
            run = run.parent
    else:
        raise FileNotFoundError(
            f"{path}: no such run folder or model file, and not a "
            f"baseline name ({', '.join(BASELINES)})"
        )
    return model, model_vecnormalize(model), run


def run_files(path: str | Path, best: bool = True) -> tuple[Path, Path | None, Path, dict]:
    """:func:`find_model` and the run's ``config.json`` data; a ``FileNotFoundError`` that
    names what is missing: the config, or the observation statistics of a model trained with
    ``normalize_obs`` (without them it would act on unnormalised observations)."""
    model, norm, run = find_model(path, best)
    cfg_file = run / "config.json"
    if not cfg_file.is_file():
        raise FileNotFoundError(f"{run}: config.json missing (needed to rebuild the env)")
    data = json.loads(cfg_file.read_text())
    if norm is None and data.get("normalize_obs", True):
        raise FileNotFoundError(
            f"{model}: trained with normalize_obs, but its VecNormalize file is not beside it"
        )
    return model, norm, run, data


def load_run(path: str | Path, best: bool = True, env=None) -> LoadedRun:
    """Load a run folder (or a model file next to its ``config.json``).

    With ``env`` (a ``formation_maneuver_v0`` env), check that the model fits its group
    (:class:`ModelEnvMismatchError` otherwise); evaluation checks when it attaches the model
    (:meth:`LoadedRun.policies`). A ``vecnormalize.pkl`` whose statistics do not have the
    model's observation shape is a :class:`ModelEnvMismatchError` too.
    """
    from .algorithms import ALGORITHMS

    model_path, norm_path, run, data = run_files(path, best)
    data["resume"] = None  # the checkpoint of a finished run need not exist any more
    from .joint import config_from_dict

    cfg = config_from_dict(data)  # TrainConfig, or JointTrainConfig for leader+follower
    model = ALGORITHMS[cfg.algo].load(str(model_path), device="cpu")
    obs_rms, clip, eps = None, 10.0, 1e-8
    if norm_path is not None:
        with open(norm_path, "rb") as fh:
            vn = pickle.load(fh)
        if vn.norm_obs:
            obs_rms, clip, eps = vn.obs_rms, vn.clip_obs, vn.epsilon
    want = _space_shape(model.observation_space)
    if obs_rms is not None and tuple(np.shape(obs_rms.mean)) != want:
        raise ModelEnvMismatchError(
            f"{model_path}: the observation statistics {norm_path} have shape "
            f"{tuple(np.shape(obs_rms.mean))} but the model takes observations of shape "
            f"{want}; likely cause: files of two different runs in one folder"
        )
    run_ = LoadedRun(TrainedPolicy(model, obs_rms, clip, eps), cfg, model_path)
    if env is not None:
        check_model_env(run_, env)
    return run_
