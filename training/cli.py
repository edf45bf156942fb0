r"""Sub-commands ``train``, ``evaluate`` and ``compare`` of ``cplx-marl``.

The root parser (:mod:`cplx_marl.studies.cli`) calls :func:`register`, which adds the three
with :func:`add_train_parser`, :func:`add_evaluate_parser` and :func:`add_compare_parser`.
Each builder registers ``func`` (``args -> exit code``) with ``set_defaults``. Torch, SB3 and
gymnasium are imported only when a command runs, so ``cplx-marl simulate`` stays light.
Arguments that name files are checked (:mod:`.arguments`) before any work starts; a bad one
is an :class:`~.arguments.ArgumentError` naming the option.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import typing
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .arguments import ArgumentError, input_file, model_zip, output_dir, output_file

_TRAIN_FIELDS_SKIPPED = ("env", "train_env", "runtime_env")


def _base_type(kind) -> type:
    """``int`` for ``int`` and ``int | None`` (likewise float); else ``str``."""
    args = [a for a in typing.get_args(kind) if a is not type(None)] or [kind]
    return int if args[0] is int else float if args[0] is float else str


def _parse_value(text: str) -> Any:
    """``key=value`` right-hand side: JSON if it parses (numbers, true, lists), else a string."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def _parse_sets(items: Sequence[str] | None, flag: str = "--set") -> dict[str, Any]:
    """``["dt=0.1", "reward_weights.collision=5"]`` to nested env kwargs."""
    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ArgumentError(f"{flag} expects key=value, got {item!r}")
        head, _, sub = key.partition(".")
        if sub:
            out.setdefault(head, {})[sub] = _parse_value(value)
        else:
            out[key] = _parse_value(value)
    return out


def _field_help(cls) -> dict[str, str]:
    """Field docstrings of a dataclass (the attribute docstrings in its source)."""
    import ast
    import inspect
    import textwrap

    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body
    out = {}
    for node, nxt in zip(body, body[1:], strict=False):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(nxt, ast.Expr)
            and isinstance(getattr(nxt, "value", None), ast.Constant)
        ):
            out[node.target.id] = " ".join(str(nxt.value.value).split())
    return out


# ------------------------------------------------------------------------ train
def add_train_parser(sub) -> argparse.ArgumentParser:
    """``cplx-marl train [--config FILE] [--FIELD VALUE ...] [--set ENV_ARG=VALUE ...]``."""
    from .config import TrainConfig
    from .rllib_config import RLlibConfig

    p = sub.add_parser(
        "train",
        help="train a leader, commander or follower policy (SB3 or RLlib)",
        description="Train with stable-baselines3 (default) or Ray "
        "RLlib (--backend rllib). Every TrainConfig field is an option; "
        "--config loads a TOML file first; options override it.",
    )
    p.add_argument(
        "--backend",
        choices=("sb3", "rllib"),
        default="sb3",
        help="sb3 (default) or rllib: multi-agent PPO on Ray RLlib; the options "
        "marked [rllib] are its extra fields",
    )
    p.add_argument("--config", help="TOML file of TrainConfig fields ([env] table: env args)")
    p.add_argument(
        "--set",
        action="append",
        metavar="ENV_ARG=VALUE",
        dest="env_set",
        help="formation_maneuver_v0 argument, e.g. --set dt=0.1 --set "
        "reward_weights.collision=5 (repeatable)",
    )
    p.add_argument(
        "--train-set",
        action="append",
        metavar="ENV_ARG=VALUE",
        dest="train_env_set",
        help="env argument for the training envs only, on top of --set (repeatable), e.g. "
        "--train-set goal_offset=[-4.5,4.5]; evaluations use the --set env",
    )
    base = {f.name for f in dataclasses.fields(TrainConfig)}
    helps = {
        **{k: f"[rllib] {v}" for k, v in _field_help(RLlibConfig).items() if k not in base},
        **_field_help(TrainConfig),
    }
    hints = typing.get_type_hints(RLlibConfig)
    for f in dataclasses.fields(RLlibConfig):
        if f.name in _TRAIN_FIELDS_SKIPPED:
            continue
        flag = "--" + f.name.replace("_", "-")
        kind = hints[f.name]
        h = helps.get(f.name, "")
        if f.name == "group":
            h += (
                ' Or "leader+follower" (with --algo mappo --env-version 1): MAPPO leaders '
                "and learned followers trained together, one model for both "
                "(cplx_marl.training.joint)."
            )
        if kind is bool:
            p.add_argument(
                flag, dest=f.name, action=argparse.BooleanOptionalAction, default=None, help=h
            )
        elif f.name == "net_arch":
            p.add_argument(flag, dest=f.name, type=int, nargs="+", default=None, help=h)
        else:
            p.add_argument(flag, dest=f.name, type=_base_type(kind), default=None, help=h)
    p.set_defaults(func=_train)
    return p


def config_from_args(args: argparse.Namespace):
    """The :class:`TrainConfig` (``--backend rllib``: :class:`RLlibConfig`) of parsed
    ``train`` arguments (TOML, then options)."""
    from .config import TrainConfig, merge_env
    from .joint import JOINT_GROUP, config_class
    from .rllib_config import RLlibConfig

    rllib = getattr(args, "backend", "sb3") == "rllib"
    cls = RLlibConfig if rllib else TrainConfig
    data: dict[str, Any] = {}
    if args.config:
        path = input_file(args.config, "--config")
        data = config_class(_toml_group(path)).from_toml(path).to_dict()
    group = args.group if args.group is not None else data.get("group")
    if group == JOINT_GROUP:
        if rllib:
            raise ArgumentError(f"--group {JOINT_GROUP} needs --backend sb3 (one SB3 MAPPO model)")
        cls = config_class(group)
    for f in dataclasses.fields(RLlibConfig):
        if f.name not in {g.name for g in dataclasses.fields(cls)}:
            if getattr(args, f.name, None) is not None:
                raise ArgumentError(f"--{f.name.replace('_', '-')} needs --backend rllib")
            continue
        value = getattr(args, f.name, None)
        if value is not None:
            data[f.name] = value
    data["env"] = merge_env(data.get("env", {}), _parse_sets(args.env_set))
    train_sets = _parse_sets(getattr(args, "train_env_set", None), "--train-set")
    data["train_env"] = merge_env(data.get("train_env", {}), train_sets)
    return cls.from_dict(data)


def _toml_group(path) -> Any:
    """The ``group`` of a TOML config file (None if unreadable: ``from_toml`` then says why)."""
    import tomllib

    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh).get("group")
    except (OSError, tomllib.TOMLDecodeError):
        return None


def _check_train_args(args: argparse.Namespace, cfg) -> None:
    """What the config's own validation cannot see: installs, devices, files and folders."""
    import importlib.util
    import warnings

    if args.backend == "rllib" and importlib.util.find_spec("ray") is None:
        raise ArgumentError(
            "--backend rllib needs Ray RLlib, which is not installed here: "
            "pip install 'cplx-marl[rllib]' (in its own venv, see the README)"
        )
    if args.backend == "sb3" and cfg.resume is not None:
        model_zip(cfg.resume, "--resume")
    output_dir(cfg.output_dir, "--output-dir")
    device = str(cfg.device)
    if device.startswith("cuda"):
        import torch

        if not torch.cuda.is_available():
            warnings.warn(
                f"--device {device}: no CUDA device on this machine; torch will "
                "fail or fall back: use --device cpu",
                UserWarning,
                stacklevel=2,
            )
        elif ":" in device and int(device.split(":")[1]) >= torch.cuda.device_count():
            raise ArgumentError(
                f"--device {device}: this machine has {torch.cuda.device_count()} CUDA device(s)"
            )


def _train(args: argparse.Namespace) -> int:
    cfg = config_from_args(args)
    _check_train_args(args, cfg)
    if args.backend == "rllib":
        from .rllib import train_rllib as main
    else:
        from .train import main

    result = main(cfg)
    print(json.dumps(dataclasses.asdict(result), indent=2))
    return 0


# ------------------------------------------------------------------------ evaluate
def add_evaluate_parser(sub) -> argparse.ArgumentParser:
    """``cplx-marl evaluate RUN_OR_MODEL|BASELINE [...] --episodes 100 [--seed 0]``."""
    p = sub.add_parser(
        "evaluate",
        help="evaluate runs, models or baselines on fixed seeds",
        description="Evaluate trained runs (folders or .zip files) and baselines "
        "(scripted, scripted-fast, ff1, ff1-dc, ff1-age, ff3, ff3-bl) on the same env and "
        "seeds; prints a Markdown table and writes JSON with --json.",
    )
    p.add_argument(
        "policies",
        nargs="+",
        metavar="RUN_OR_MODEL",
        help="run folder, model .zip, or baseline name",
    )
    p.add_argument("--episodes", type=int, default=100, help="episodes (default 100)")
    p.add_argument("--seed", type=int, default=0, help="first seed (default 0)")
    p.add_argument(
        "--task",
        choices=("passage", "track"),
        default=None,
        help="env task when only baselines are given",
    )
    p.add_argument(
        "--group",
        choices=("leader", "commander", "follower"),
        default=None,
        help="learning group when only baselines are given",
    )
    p.add_argument(
        "--set",
        action="append",
        metavar="ENV_ARG=VALUE",
        dest="env_set",
        help="env argument overriding the run's (e.g. --set observation_noise=0.05)",
    )
    p.add_argument(
        "--final",
        action="store_true",
        help="use model.zip of a run folder instead of best_model.zip",
    )
    p.add_argument(
        "--cbf-shield",
        action="store_true",
        help="filter every follower agent's action by the per-agent CBF-QP on the agents "
        "near it (cplx_marl.baselines.shield; needs daqp: pip install 'cplx-marl[safety]')",
    )
    p.add_argument(
        "--by-goal-offset",
        action="store_true",
        help="passage: also the success per bin of the goal's signed lateral offset from "
        "the gap (goal_y - gap_y in formation sizes R: < -0.5 R, within, >= 0.5 R), and "
        "the centroid's lateral velocity past the walls against the goal's side, and the "
        "leaders' heading (does the formation turn itself around?)",
    )
    p.add_argument("--json", metavar="FILE", help="also write the table as JSON to FILE")
    p.set_defaults(func=_evaluate)
    return p


def _evaluate(args: argparse.Namespace) -> int:
    from .config import GROUP_ENV
    from .evaluate import evaluate_many_episodes, to_json, to_markdown

    if args.episodes < 1:
        raise ArgumentError(f"--episodes must be >= 1, got {args.episodes}")
    env_kwargs = None
    if args.task or args.group:
        if not (args.task and args.group):
            raise ArgumentError("--task and --group go together: give both")
        env_kwargs = {"task": args.task, **GROUP_ENV[args.group]}
    if args.json:
        output_file(args.json, "--json")  # before the evaluation, not after it
    for name in args.policies:
        _check_policy_argument(name, best=not args.final)
    from .policies import is_baseline

    if env_kwargs is None and all(is_baseline(n) for n in args.policies):
        raise ArgumentError(
            "only baselines given: name their env with --task and --group "
            "(e.g. --task passage --group leader)"
        )
    if args.by_goal_offset:
        _check_passage(args, env_kwargs)
    rows, episodes, kw = evaluate_many_episodes(
        args.policies,
        env_kwargs,
        args.episodes,
        args.seed,
        _parse_sets(args.env_set),
        best=not args.final,
        shield=args.cbf_shield,
    )
    print(to_markdown(rows))
    meta = {}
    if args.by_goal_offset:
        meta["by_goal_offset"] = _by_goal_offset(episodes, kw)
        meta["heading"] = _heading(episodes, kw)
    if args.json:
        Path(args.json).write_text(
            to_json(
                rows,
                episodes=args.episodes,
                seed=args.seed,
                overrides=_parse_sets(args.env_set),
                cbf_shield=args.cbf_shield,
                **meta,
            )
            + "\n"
        )
    return 0


def _check_passage(args: argparse.Namespace, env_kwargs: dict | None) -> None:
    """``--by-goal-offset`` on an env whose task is ``passage``, before any episode runs: the
    task of ``--set``, else of ``--task``, else of the first SB3 run given."""
    from .policies import is_baseline, run_files
    from .rllib_runs import is_rllib_run

    task = _parse_sets(args.env_set).get("task") or (env_kwargs or {}).get("task")
    for name in args.policies:
        if task is not None:
            break
        if not is_baseline(name) and not is_rllib_run(Path(name)):
            task = run_files(name, best=not args.final)[3].get("task")
    if task is not None and task != "passage":  # None (RLlib runs): _by_goal_offset checks
        raise ArgumentError(f"--by-goal-offset needs a passage env, this one has task={task!r}")


def _heading(episodes: dict, env_kwargs: dict) -> dict[str, dict]:
    """Print the leaders' heading table (after the goal-offset tables); ``{label: summary}``."""
    from .passage_heading import heading_summary, heading_table

    summaries = {label: heading_summary(eps, env_kwargs) for label, eps in episodes.items()}
    print("\n".join(heading_table(summaries)))
    return summaries


def _by_goal_offset(episodes: dict, env_kwargs: dict) -> dict[str, list[dict]]:
    """Print the signed goal-offset and steering tables; ``{label: [{lo, hi, episodes,
    success_rate}]}`` (an unbounded edge and the rate of an empty bin as null)."""
    from .goal_offset import SIGNED_EDGES, offset_cells, offset_table, steering_table

    if env_kwargs.get("task") != "passage":
        raise ArgumentError(
            f"--by-goal-offset needs a passage env, this one has task={env_kwargs.get('task')!r}"
        )

    def finite(v: float) -> float | None:
        return v if math.isfinite(v) else None

    envs = dict.fromkeys(episodes, env_kwargs)
    cells = offset_cells(episodes, envs, signed=True)
    print("\n".join(offset_table(episodes, envs, signed=True, cells=cells)))
    print("\n".join(steering_table(episodes, envs)))
    bins = list(zip(SIGNED_EDGES[:-1], SIGNED_EDGES[1:], strict=True))
    return {
        label: [
            {"lo": finite(lo), "hi": finite(hi), "episodes": n, "success_rate": finite(rate)}
            for (lo, hi), (rate, n) in zip(bins, row, strict=True)
        ]
        for label, row in cells.items()
    }


def _check_policy_argument(name: str, best: bool) -> None:
    """A baseline name, an RLlib run, or an SB3 run folder / model file that loads."""
    from .policies import BASELINES, is_baseline, run_files

    if is_baseline(name):
        return
    p = Path(name)
    if not p.exists() and not p.with_suffix(".zip").exists():
        raise ArgumentError(
            f"policy {name!r}: no such run folder or model file, and not a "
            f"baseline name ({', '.join(BASELINES)})"
        )
    if (p / "config.json").is_file() or (p / "rllib_checkpoint.json").is_file():
        from .rllib_runs import is_rllib_run

        if is_rllib_run(p):
            return
    try:
        model, _, _, _ = run_files(p, best)
    except FileNotFoundError as exc:
        raise ArgumentError(f"policy {name!r}: {exc}") from None
    model_zip(model, f"policy {name!r}:")


# ------------------------------------------------------------------------ compare
def add_compare_parser(sub) -> argparse.ArgumentParser:
    """``cplx-marl compare [--models models] [--out out/compare] [--episodes N]``."""
    p = sub.add_parser(
        "compare",
        help="run the two studies on trained models; write a report",
        description="Study 1 (learned vs scripted leaders on passage) and "
        "study 2 (learned vs ff1/ff3 followers on track): Markdown report "
        "with tables and PNG plots.",
    )
    p.add_argument("--models", default="models", help="folder of the shipped models")
    p.add_argument("--out", default="out/compare", help="report folder")
    p.add_argument(
        "--episodes",
        type=int,
        default=30,
        help="episodes per table row (default 30; the README tables use 100)",
    )
    p.add_argument("--seed", type=int, default=0, help="first seed (study 2)")
    p.add_argument(
        "--sweep-episodes",
        type=int,
        default=None,
        help="episodes per level of study 2's noise and perturbation sweeps "
        "(default max(5, episodes / 3))",
    )
    p.add_argument(
        "--study1-seed",
        type=int,
        default=None,
        help="first held-out seed of study 1 (default 1000, seeds no run trained on)",
    )
    p.add_argument(
        "--studies",
        nargs="+",
        default=["1", "2"],
        choices=["1", "2", "formations", "sweep"],
        help="studies to run: 1 (leaders on passage), 2 (followers on track), formations "
        "(study 2 across unseen formations, seed rows of models/seeds.toml [followers]), "
        "sweep (those rows under delays, dropout, acceleration limits, double integrator); "
        "default 1 2",
    )
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="formations study: an env argument for every row (a perturbation level), repeatable",
    )
    p.set_defaults(func=_compare)
    return p


def _compare(args: argparse.Namespace) -> int:
    from .compare import main as compare_main

    if args.episodes < 1:
        raise ArgumentError(f"--episodes must be >= 1, got {args.episodes}")
    if args.study1_seed is not None and args.study1_seed < 0:
        raise ArgumentError(f"--study1-seed must be >= 0, got {args.study1_seed}")
    if args.sweep_episodes is not None and args.sweep_episodes < 1:
        raise ArgumentError(f"--sweep-episodes must be >= 1, got {args.sweep_episodes}")
    overrides = _parse_sets(args.overrides)
    output_dir(args.out, "--out")
    extra = {} if args.study1_seed is None else {"study1_seed": args.study1_seed}
    path = compare_main(
        args.models,
        args.out,
        episodes=args.episodes,
        seed=args.seed,
        sweep_episodes=args.sweep_episodes,
        studies=tuple(dict.fromkeys(args.studies)),
        overrides=overrides,
        **extra,
    )
    print(f"wrote {path}")
    return 0


def register(sub) -> None:
    """Add ``train``, ``evaluate`` and ``compare`` to ``sub`` (an argparse sub-parser action)."""
    add_train_parser(sub)
    add_evaluate_parser(sub)
    add_compare_parser(sub)
