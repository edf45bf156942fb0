r"""Random planar formations and maneuvers, seeded: the scenario sampler behind ``"random"``.

A draw (:func:`sample_scenario`) takes a :class:`RandomSpec` and a seed and returns a
validated :class:`~cplx_marl.Scenario`:

1. ``n`` uniform in ``n_range`` and ``m`` uniform in ``leaders_range`` (m < n);
2. the nominal positions r: uniform in a disc of radius ``min_spacing * sqrt(n / packing)``,
   each new point at least ``min_spacing`` from the others (rejection);
3. the leaders: m agents chosen at random, renumbered first (eq. loi's order);
4. the graph: :func:`cplx_marl.affine.complex_graph` (two neighbours per follower, acyclic,
   two-reachable), and :class:`~cplx_marl.Formation`, which checks localizability; a draw it
   rejects (ill-conditioned beyond ``max_condition``) is redrawn, and counted;
5. the maneuver (eq. ti): a translation by a distance in ``translation_range`` in a uniform
   direction, a rotation by an angle in ``rotation_deg_range`` and a scaling to
   ``h`` in ``scale_range``, each over ``[0, maneuver_end]``, then a hold to ``duration``;
6. gains: ``alpha_1`` as given; ``alpha_2 = gain_margin`` times the sharp sliding bound of
   :func:`cplx_marl.gains.sharp_gain_bound_for` along this maneuver (at least
   ``min_alpha_2``);
7. initial offsets: uniform in a disc of radius ``initial_offset * min_spacing`` per agent.

The same seed gives the same scenario, bit for bit (one ``numpy.random.default_rng(seed)``
stream; redraws continue that stream). ``RandomDraw.redraws`` says how many formations of
this draw were rejected. Env users pass the fields of :class:`RandomSpec` as
``scenario="random"`` arguments or a ``[formation.random]`` TOML table
(docs/scenario-format.md, section "Random formations").

Files: a scenario file with a ``[formation.random]`` table is read by
:func:`load_random_formations` (a :class:`RandomFormations`: the spec and the env-side
``follower_speed_per_size``); one of its draws is named ``"file.toml#seed=S[&n=N][&m=M]"``
(:func:`random_draw_name`) and loaded by :func:`load_scenario_or_draw`, which the envs use
in place of :func:`cplx_marl.scenario.load_scenario`.
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass, fields
from functools import lru_cache
from pathlib import Path

import numpy as np

from .affine.graphs import complex_graph
from .errors import FormationError, ScenarioError
from .formation import Formation
from .gains import sharp_gain_bound_for
from .maneuver import Maneuver, Segment
from .scenario import (
    DRAW_MARK,
    Scenario,
    list_scenarios,
    load_scenario,
    random_table,
    read_scenario_text,
)

#: Attempts at placing one point at the minimum spacing before the disc grows by 10 %.
_PLACEMENT_TRIES = 200


@dataclass(frozen=True)
class RandomSpec:
    """Ranges of a random scenario (module docstring); every range is ``(low, high)``."""

    n_range: tuple[int, int] = (6, 20)
    leaders_range: tuple[int, int] = (3, 3)
    min_spacing: float = 1.0
    packing: float = 0.3
    translation_range: tuple[float, float] = (5.0, 20.0)
    rotation_deg_range: tuple[float, float] = (-60.0, 60.0)
    scale_range: tuple[float, float] = (0.6, 1.4)
    maneuver_end: float = 6.0
    duration: float = 10.0
    dt: float = 0.01
    alpha_1: float = 2.0
    gain_margin: float = 1.5
    min_alpha_2: float = 1.0
    initial_offset: float = 0.3
    max_condition: float = 1e6
    max_redraws: int = 100

    def __post_init__(self) -> None:
        for name in ("n_range", "leaders_range"):
            lo, hi = _pair(getattr(self, name), name)
            if lo != int(lo) or hi != int(hi):
                raise _arg(name, f"must hold integers, got {getattr(self, name)!r}")
            object.__setattr__(self, name, (int(lo), int(hi)))
        if self.leaders_range[0] < 2:
            raise _arg("leaders_range", f"needs at least 2 leaders, got {self.leaders_range}")
        if self.n_range[0] <= self.leaders_range[1]:
            raise _arg(
                "n_range",
                f"{self.n_range} must exceed the largest number of leaders "
                f"{self.leaders_range[1]} (every draw needs a follower)",
            )
        for name in ("translation_range", "rotation_deg_range", "scale_range"):
            object.__setattr__(self, name, _pair(getattr(self, name), name))
        if self.scale_range[0] <= 0:
            raise _arg("scale_range", f"scales must be > 0, got {self.scale_range}")
        if self.translation_range[0] < 0:
            raise _arg("translation_range", f"distances must be >= 0, got {self.translation_range}")
        for name, low, strict in (
            ("min_spacing", 0, True),
            ("packing", 0, True),
            ("maneuver_end", 0, True),
            ("duration", 0, True),
            ("dt", 0, True),
            ("alpha_1", 0, True),
            ("gain_margin", 0, True),
            ("min_alpha_2", 0, False),
            ("initial_offset", 0, False),
            ("max_condition", 1, True),
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise _arg(name, f"must be a finite number, got {v!r}")
            if v < low or (strict and v == low):
                raise _arg(name, f"must be {'>' if strict else '>='} {low}, got {v}")
            object.__setattr__(self, name, float(v))
        if self.packing > 0.7:
            raise _arg("packing", f"must be <= 0.7 (disc packing density), got {self.packing}")
        if self.duration < self.maneuver_end:
            raise _arg(
                "duration", f"{self.duration} is shorter than maneuver_end {self.maneuver_end}"
            )
        if (
            isinstance(self.max_redraws, bool)
            or not isinstance(self.max_redraws, int)
            or self.max_redraws < 0
        ):
            raise _arg("max_redraws", f"must be an integer >= 0, got {self.max_redraws!r}")

    @classmethod
    def from_mapping(cls, values: dict, *, where: str = "random scenario") -> RandomSpec:
        """From ``scenario="random"`` arguments or a ``[formation.random]`` table."""
        known = {f.name for f in fields(cls)}
        bad = sorted(set(values) - known)
        if bad:
            raise ScenarioError(
                f"{where}: unknown argument {bad[0]!r}; known: {', '.join(sorted(known))}"
            )
        vals = {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()}
        return cls(**vals)


@dataclass(frozen=True)
class RandomDraw:
    """One sampled scenario, the seed it came from and how many formations were redrawn."""

    scenario: Scenario
    seed: int
    redraws: int


def _arg(name: str, reason: str) -> ScenarioError:
    return ScenarioError(f"random scenario: argument {name!r} {reason}")


def _pair(value: object, name: str) -> tuple[float, float]:
    try:
        lo, hi = value  # type: ignore[misc]
        lo, hi = float(lo), float(hi)
    except (TypeError, ValueError):
        raise _arg(name, f"must be a pair (low, high), got {value!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
        raise _arg(name, f"must be a finite pair with low <= high, got {value!r}")
    return lo, hi


def _points(rng: np.random.Generator, n: int, spacing: float, packing: float) -> np.ndarray:
    radius = spacing * math.sqrt(n / packing)
    pts: list[complex] = []
    while len(pts) < n:
        for _ in range(_PLACEMENT_TRIES):
            z = radius * math.sqrt(rng.uniform()) * np.exp(2j * np.pi * rng.uniform())
            if all(abs(z - q) >= spacing for q in pts):
                pts.append(complex(z))
                break
        else:
            radius *= 1.1
    return np.array(pts)


def sample_scenario(
    spec: RandomSpec | None = None, seed: int = 0, *, name: str = "random"
) -> RandomDraw:
    """A random scenario drawn by ``spec`` from ``seed`` (module docstring).

    Raises ScenarioError if ``max_redraws`` consecutive formations are rejected (the message
    quotes the last reason).
    """
    spec = RandomSpec() if spec is None else spec
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise _arg("seed", f"must be an integer >= 0, got {seed!r}")
    rng = np.random.default_rng(int(seed))
    last: FormationError | None = None
    for redraws in range(spec.max_redraws + 1):
        n = int(rng.integers(spec.n_range[0], spec.n_range[1] + 1))
        m = int(rng.integers(spec.leaders_range[0], spec.leaders_range[1] + 1))
        r = _points(rng, n, spec.min_spacing, spec.packing)
        r = r - r.mean()
        leaders = rng.choice(n, size=m, replace=False)
        order = np.concatenate([np.sort(leaders), np.setdiff1d(np.arange(n), leaders)])
        r = r[order]
        try:
            nb = complex_graph(r, m)
            F = Formation(r, nb, m, max_condition=spec.max_condition, label=f"{name} (seed {seed})")
        except FormationError as exc:
            last = exc
            continue
        dist = rng.uniform(*spec.translation_range)
        direction = np.exp(2j * np.pi * rng.uniform())
        rot = math.radians(rng.uniform(*spec.rotation_deg_range))
        h = rng.uniform(*spec.scale_range)
        T = spec.maneuver_end
        man = Maneuver(
            F,
            [
                Segment("translation", 0.0, T, complex(dist * direction)),
                Segment("rotation", 0.0, T, rot),
                Segment("scale", 0.0, T, h),
            ],
        )
        rho = spec.initial_offset * spec.min_spacing * np.sqrt(rng.uniform(size=n))
        offsets = rho * np.exp(2j * np.pi * rng.uniform(size=n))
        p_L0 = r[:m] + offsets[:m]
        t_grid = np.arange(0.0, spec.duration + 0.5 * spec.dt, spec.dt)
        bound = sharp_gain_bound_for(F, man, t_grid, p_L0)
        alpha_2 = max(spec.gain_margin * bound, spec.min_alpha_2)
        sc = Scenario(
            name=name,
            description=f"random formation: {n} agents, {m} leaders, seed {seed}",
            dim=2,
            formation=F,
            maneuver=man,
            alpha_1=spec.alpha_1,
            alpha_2=float(alpha_2),
            dt=spec.dt,
            duration=spec.duration,
            integrator="exact",
            follower_law="ff1",
            initial_offsets=offsets,
        )
        return RandomDraw(sc, int(seed), redraws)
    raise ScenarioError(
        f"random scenario (seed {seed}): no localizable formation in "
        f"{spec.max_redraws + 1} draws; last reason: {last}"
    )


# ---------------------------------------------------------------------- files of random formations
@dataclass(frozen=True)
class RandomFormations:
    """A ``[formation.random]`` file: the sampler's spec and the env-side settings.

    Attributes
    ----------
    spec : RandomSpec
        The ranges of a draw (docs/scenario-format.md, section "Random formations").
    follower_speed_per_size : float or None
        If set, an env gives each draw ``max_follower_speed = follower_speed_per_size * R``
        (R: the draw's nominal size), so a follower action means the same on every size.
    name, description, source : str
    """

    spec: RandomSpec
    follower_speed_per_size: float | None
    name: str
    description: str
    source: str


def load_random_formations(name_or_path: str | os.PathLike[str]) -> RandomFormations | None:
    """The random formations of a ``[formation.random]`` file; None for a fixed scenario.

    Every key of the table is checked (unknown keys, ranges); errors name the file,
    ``formation.random`` and the key. A draw name is one fixed scenario, hence None.
    """
    if isinstance(name_or_path, str) and DRAW_MARK in name_or_path:
        return None
    text, source = read_scenario_text(name_or_path)
    data = random_table(text, source)
    if data is None:
        return None
    label = os.path.basename(source) or source
    table = dict(data["formation"]["random"])
    key = "formation.random.follower_speed_per_size"
    speed = table.pop("follower_speed_per_size", None)
    if speed is not None:
        if isinstance(speed, bool) or not isinstance(speed, int | float):
            raise ScenarioError(f"{label}: {key}: must be a number, got {speed!r}")
        if not (math.isfinite(speed) and speed > 0):
            raise ScenarioError(f"{label}: {key}: must be a finite number > 0 (1/s), got {speed}")
        speed = float(speed)
    try:
        spec = RandomSpec.from_mapping(table, where=f"{label}: formation.random")
    except ScenarioError as exc:
        raise ScenarioError(f"{label}: formation.random: {exc}") from None
    except TypeError as exc:  # e.g. a bool where a pair belongs
        raise ScenarioError(f"{label}: formation.random: {exc}") from None
    name = data.get("name", os.path.splitext(label)[0])
    return RandomFormations(spec, speed, name, data.get("description", ""), source)


def random_draw_name(
    source: str | os.PathLike[str], seed: int, n: int | None = None, m: int | None = None
) -> str:
    """The scenario name of one draw, ``"file.toml#seed=S[&n=N][&m=M]"`` (:func:`random_draw`)."""
    parts = [f"seed={int(seed)}"]
    parts += [f"{k}={int(v)}" for k, v in (("n", n), ("m", m)) if v is not None]
    return f"{os.fspath(source)}{DRAW_MARK}{'&'.join(parts)}"


def _draw_fragment(name: str, fragment: str) -> dict[str, int]:
    out: dict[str, int] = {}
    for part in fragment.split("&"):
        key, eq, value = part.partition("=")
        if key not in ("seed", "n", "m") or not eq or key in out:
            raise ScenarioError(
                f"{name}: a draw is named 'file.toml{DRAW_MARK}seed=S' with optional "
                f"'&n=N' and '&m=M', got {DRAW_MARK}{fragment!r}"
            )
        try:
            out[key] = int(value)
        except ValueError:
            raise ScenarioError(f"{name}: draw {key}= must be an integer, got {value!r}") from None
    if "seed" not in out:
        raise ScenarioError(f"{name}: a draw needs seed=S, got {DRAW_MARK}{fragment!r}")
    return out


def load_scenario_or_draw(name_or_path: str | os.PathLike[str]) -> Scenario:
    """:func:`cplx_marl.scenario.load_scenario`, and one draw of a ``[formation.random]``
    file by its name ``"file.toml#seed=S[&n=N][&m=M]"`` (:func:`random_draw`)."""
    if isinstance(name_or_path, str) and DRAW_MARK in name_or_path:
        if name_or_path in list_scenarios():  # pragma: no cover - shipped names have no '#'
            return load_scenario(name_or_path)
        path, fragment = name_or_path.split(DRAW_MARK, 1)
        return random_draw(path, **_draw_fragment(name_or_path, fragment)).scenario
    return load_scenario(name_or_path)


def random_draw(
    source: str | os.PathLike[str], seed: int, n: int | None = None, m: int | None = None
) -> RandomDraw:
    """Draw ``seed`` of a ``[formation.random]`` file (:func:`sample_scenario`).

    ``n`` / ``m`` fix the number of agents / leaders (each must lie in the spec's range);
    the draw then uses the spec with that range narrowed to the one value. Draws are cached
    (per file and modification time), so an env that draws and then resolves the draw's
    name samples once.
    """
    path = Path(source)
    rf = load_random_formations(path) if path.is_file() else None
    if rf is None:
        raise ScenarioError(
            f"{os.fspath(source)}: a draw ({DRAW_MARK}seed=S) needs a file with a "
            "[formation.random] table"
        )
    for key, value, rng in (("n", n, rf.spec.n_range), ("m", m, rf.spec.leaders_range)):
        if value is not None and not rng[0] <= value <= rng[1]:
            raise ScenarioError(
                f"{path.name}: draw {key}={value} is outside the file's "
                f"{'n_range' if key == 'n' else 'leaders_range'} {list(rng)}"
            )
    return _cached_draw(str(path.resolve()), path.stat().st_mtime_ns, int(seed), n, m)


@lru_cache(maxsize=256)
def _cached_draw(path: str, mtime: int, seed: int, n: int | None, m: int | None) -> RandomDraw:
    rf = load_random_formations(path)
    assert rf is not None  # checked by random_draw
    fixed = {k: (v, v) for k, v in (("n_range", n), ("leaders_range", m)) if v is not None}
    return sample_scenario(dataclasses.replace(rf.spec, **fixed), seed, name=rf.name)
