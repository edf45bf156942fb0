r"""``cplx-marl render POLICY --out episode.gif``: a video of one episode of any policy.

The policy is what ``cplx-marl evaluate`` takes: an SB3 run folder or model ``.zip`` (its
env comes from the run's ``config.json``) or a baseline name (``scripted``, ``ff1``,
``ff3``, ``ff3-bl``; its env from ``--task`` and ``--group``). The env and the policies are
built by :mod:`cplx_marl.training.evaluate` (:func:`~cplx_marl.training.evaluate.make_env`,
:func:`~cplx_marl.training.evaluate.policies_for`,
:func:`~cplx_marl.training.evaluate.resolve_sources`), so a video shows the episode that
``evaluate`` scores on the same seed.

Frames are the env's own ``render_mode="rgb_array"`` frames (:mod:`cplx_marl.envs.rendering`:
leaders blue, followers red, their targets faded, walls, the goal region; a 3-D formation as
its x-y projection beside an x-z view): the reset state, then every ``every``-th step, and
the last step. They are written with matplotlib's animation writers: ``.gif`` with
``PillowWriter`` (Pillow comes with matplotlib), ``.mp4`` with ``FFMpegWriter`` when ffmpeg
is installed. ``--out`` is checked before the episode runs.
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any, NamedTuple

from cplx_marl.errors import FormationError
from cplx_marl.training.arguments import ArgumentError, output_file

#: Video formats by extension.
SUFFIXES = (".gif", ".mp4")
BASELINE_TASK = "passage"
#: Browsers play a GIF frame shorter than 20 ms for 100 ms: the default rate stays below.
GIF_MAX_FPS = 50


class RenderedEpisode(NamedTuple):
    """What :func:`render_episode` wrote: the video file and its number of frames."""

    path: Path
    frames: int


def check_out(path: str | os.PathLike, option: str = "--out") -> Path:
    """A video path that can be written: ``.gif``, or ``.mp4`` when ffmpeg is installed."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix not in SUFFIXES:
        raise ArgumentError(
            f"{option} {str(p)!r}: a video is written as .gif or .mp4, not "
            f"{suffix or 'a file without an extension'}"
        )
    output_file(p, option)
    if suffix == ".mp4":
        from matplotlib.animation import FFMpegWriter

        if not FFMpegWriter.isAvailable():
            raise ArgumentError(
                f"{option} {str(p)!r}: writing .mp4 needs ffmpeg, which is "
                "missing here (not on PATH nor in matplotlib's "
                "animation.ffmpeg_path): install it or write a .gif"
            )
    return p


def default_fps(dt: float, every: int, out: str | os.PathLike) -> float:
    """Real time, ``1 / (dt * every)``; for a ``.gif`` at most :data:`GIF_MAX_FPS`."""
    fps = 1.0 / (dt * every)
    return min(fps, GIF_MAX_FPS) if Path(out).suffix.lower() == ".gif" else fps


def _env_kwargs(
    source,
    task: str | None,
    group: str | None,
    env_overrides: Mapping[str, Any] | None,
    env_from=None,
) -> dict[str, Any]:
    """The env of a trained run (its config), or of a baseline (``env_from``'s config, else
    ``task`` and ``group``)."""
    from cplx_marl.training.config import GROUP_ENV
    from cplx_marl.training.policies import LoadedRun

    run = source if isinstance(source, LoadedRun) else env_from
    if run is not None:
        cfg = run.config
        for option, given, own in (("--task", task, cfg.task), ("--group", group, cfg.group)):
            if given is not None and given != own:
                raise ArgumentError(
                    f"{option} {given}: the run {str(run.path)!r} was "
                    f"trained with {option} {own}; leave {option} out"
                )
        kwargs = cfg.env_kwargs()
    else:
        if group is None:
            group = "follower" if source.startswith("ff") else "leader"
        kwargs = {"task": task or BASELINE_TASK, **GROUP_ENV[group]}
    return {**kwargs, **(env_overrides or {}), "render_mode": "rgb_array"}


def render_episode(
    source,
    out: str | os.PathLike,
    *,
    task: str | None = None,
    group: str | None = None,
    env_overrides: Mapping[str, Any] | None = None,
    seed: int = 0,
    max_steps: int | None = None,
    fps: float | None = None,
    every: int = 1,
    best: bool = True,
    env_from=None,
) -> RenderedEpisode:
    """Run one episode of ``source`` and write it as a video at ``out`` (``.gif``/``.mp4``).

    Parameters
    ----------
    source : str or LoadedRun
        A run folder, a model ``.zip``, a baseline name or a loaded run.
    task, group : str, optional
        The env of a baseline (default ``passage``; ``leader`` for ``scripted``,
        ``follower`` for ``ff*``). A trained run uses its own; giving another is an error.
    env_overrides : mapping, optional
        ``formation_maneuver_v0`` arguments over those (``--set``), e.g.
        ``{"scenario": "paper_3d"}``.
    seed : int
        Seed of the episode (``reset(seed=seed)``).
    max_steps : int, optional
        Stop after this many steps (default: when the episode ends).
    fps : float, optional
        Frames per second of the video (default: real time, ``1 / (dt * every)``, at most
        :data:`GIF_MAX_FPS` for a GIF).
    every : int
        One frame every ``every`` steps (plus the reset state and the last step).
    best : bool
        ``best_model.zip`` of a run folder (else ``model.zip``).
    env_from : str or LoadedRun, optional
        For a baseline: the env of this trained run (its task, group and env arguments),
        as ``cplx-marl evaluate RUN BASELINE`` compares them.

    Returns
    -------
    RenderedEpisode
        ``(path, frames)``.
    """
    if every < 1:
        raise ArgumentError(f"--every must be >= 1, got {every}")
    if max_steps is not None and max_steps < 1:
        raise ArgumentError(f"--max-steps must be >= 1, got {max_steps}")
    if fps is not None and not fps > 0:
        raise ArgumentError(f"--fps must be > 0, got {fps}")
    path = check_out(out)
    from cplx_marl.training.evaluate import make_env, policies_for, resolve_sources
    from cplx_marl.training.policies import LoadedRun

    def resolve(name, what: str):
        if not isinstance(name, str | os.PathLike):
            return name
        try:
            return resolve_sources([str(name)], best)[str(name)]
        except FileNotFoundError as exc:
            raise ArgumentError(f"{what} {str(name)!r}: {exc}") from None

    source = resolve(source, "policy")
    env_from = resolve(env_from, "--env-from")
    if isinstance(source, LoadedRun) and env_from is not None:
        raise ArgumentError("--env-from is for a baseline; a trained run uses its own env")
    if env_from is not None and not isinstance(env_from, LoadedRun):
        raise ArgumentError(
            f"--env-from {env_from!r}: a trained run folder or model, not a baseline"
        )
    tap = make_env(_env_kwargs(source, task, group, env_overrides, env_from))
    try:
        try:
            policies = policies_for(source, tap)
        except FormationError:  # the model does not fit this env: its message says why
            raise
        except ValueError as exc:  # a baseline that does not drive this env's agents
            raise ArgumentError(f"policy {source!r}: {exc}") from None
        frames = _episode_frames(tap, policies, seed, max_steps, every)
        first = next(frames)
        rate = fps if fps is not None else default_fps(tap.unwrapped.dt, every, path)
        count = _write(path, first, frames, rate)
    finally:
        tap.close()
    return RenderedEpisode(path, count)


def _episode_frames(tap, policies, seed: int, max_steps: int | None, every: int):
    """The frames of one episode: reset, every ``every``-th step, the last step."""
    obs, _ = tap.reset(seed=seed)
    yield tap.render()
    steps, drawn = 0, True
    while tap.agents and (max_steps is None or steps < max_steps):
        actions = {a: policies[a].predict(obs[a], deterministic=True)[0] for a in tap.agents}
        obs, *_ = tap.step(actions)
        steps += 1
        drawn = steps % every == 0
        if drawn:
            yield tap.render()
    if not drawn:
        yield tap.render()


def _write(path: Path, first, frames, fps: float) -> int:
    """Write ``first`` and then ``frames`` (``(H, W, 3)`` uint8) as a video; the count."""
    from matplotlib.animation import FFMpegWriter, PillowWriter
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    height, width = first.shape[:2]
    dpi = 100
    fig = Figure(figsize=(width / dpi, height / dpi), dpi=dpi)
    FigureCanvasAgg(fig)
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_axis_off()
    image = ax.imshow(first, interpolation="nearest")
    writer = (
        PillowWriter(fps=fps)
        if path.suffix.lower() == ".gif"
        else FFMpegWriter(fps=fps, codec="h264")
    )
    # Written next to ``path`` and renamed at the end: an episode that fails half-way (or
    # Ctrl-C) leaves no truncated video, nor an older one overwritten.
    partial = path.with_name(f".{path.stem}.partial{path.suffix}")
    count = 1
    try:
        with writer.saving(fig, str(partial), dpi):
            writer.grab_frame()
            for frame in frames:
                image.set_data(frame)
                writer.grab_frame()
                count += 1
        os.replace(partial, path)
    finally:
        partial.unlink(missing_ok=True)
    return count


# ------------------------------------------------------------------------ command line
def register(sub) -> argparse.ArgumentParser:
    """Add the ``render`` sub-command to ``sub`` (an argparse sub-parser action)."""
    p = sub.add_parser(
        "render",
        help="write a video (.gif, .mp4) of one episode of a run, model or baseline",
        description="Run one seeded episode of a trained run (folder or .zip) "
        "or a baseline (scripted, ff1, ff1-dc, ff1-age, ff3, ff3-bl) and write the env's "
        "frames as a .gif (or .mp4 with ffmpeg).",
    )
    p.add_argument(
        "policy",
        metavar="RUN_OR_MODEL_OR_BASELINE",
        help="run folder, model .zip, or baseline name",
    )
    p.add_argument(
        "--task",
        choices=("passage", "track"),
        default=None,
        help=f"env task of a baseline (default {BASELINE_TASK}); a run uses its own",
    )
    p.add_argument(
        "--group",
        choices=("leader", "commander", "follower"),
        default=None,
        help="learning group of a baseline (default leader for scripted, follower "
        "for ff*); a run uses its own",
    )
    p.add_argument(
        "--env-from",
        metavar="RUN",
        default=None,
        help="a baseline on the env of this trained run (its task, group and env "
        "arguments), e.g. scripted --env-from models/passage_commander",
    )
    p.add_argument(
        "--set",
        action="append",
        metavar="ENV_ARG=VALUE",
        dest="env_set",
        help="env argument, e.g. --set scenario=paper_3d (repeatable)",
    )
    p.add_argument("--seed", type=int, metavar="S", default=0, help="episode seed (default 0)")
    p.add_argument(
        "--max-steps",
        type=int,
        metavar="N",
        default=None,
        help="stop after N steps (default: the whole episode)",
    )
    p.add_argument(
        "--every", type=int, metavar="K", default=1, help="one frame every K steps (default 1)"
    )
    p.add_argument(
        "--fps",
        type=float,
        metavar="F",
        default=None,
        help="frames per second (default: real time, 1 / (dt * every), at most "
        f"{GIF_MAX_FPS} for a .gif: use --every for real time at a small dt)",
    )
    p.add_argument(
        "--final",
        action="store_true",
        help="use model.zip of a run folder instead of best_model.zip",
    )
    p.add_argument(
        "--out", required=True, metavar="FILE", help="video file: .gif, or .mp4 (needs ffmpeg)"
    )
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """``cplx-marl render``: returns the exit code."""
    from cplx_marl.training.cli import _check_policy_argument, _parse_sets

    check_out(args.out)  # before loading a model or running the episode
    overrides = _parse_sets(args.env_set)
    _check_policy_argument(args.policy, best=not args.final)
    if args.env_from is not None:
        _check_policy_argument(args.env_from, best=not args.final)
    video = render_episode(
        args.policy,
        args.out,
        task=args.task,
        group=args.group,
        env_overrides=overrides,
        seed=args.seed,
        max_steps=args.max_steps,
        fps=args.fps,
        every=args.every,
        best=not args.final,
        env_from=args.env_from,
    )
    print(f"wrote {video.path} ({video.frames} frames)")
    return 0
