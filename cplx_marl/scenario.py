r"""Scenario files: a nominal formation, a maneuver, gains and simulation settings in TOML.

The file format is documented field by field in ``docs/scenario-format.md``. Shipped
scenarios live in the package ``cplx_marl.scenarios`` (``paper_2d``, ``paper_3d``, ...) and
are loaded by name; anything else is a filesystem path::

    sc = load_scenario("paper_2d")
    p0 = sc.initial_positions()           # p(0) = p*(0) + initial offsets
    p_star, dp_star = sc.maneuver.targets(0.5)

Loading validates everything before any simulation or training starts: unknown keys (typos),
wrong types or lengths, indices out of range and every FormationError of the formation and
the maneuver are raised as :class:`~cplx_marl.errors.ScenarioError`, prefixed with the file
name and the TOML key path, e.g. ``my.toml: maneuver.segment[2].to: ...``.
"""

from __future__ import annotations

import json
import math
import os
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from .dynamics import FOLLOWER_LAWS
from .errors import FormationError, ScenarioError
from .formation import Formation
from .formation3d import PLANES, Formation3D
from .maneuver import SEGMENT_KINDS, Maneuver, Maneuver3D, Segment

INTEGRATORS = ("exact", "rk4", "euler")

#: Scenario field -> TOML key path, so that field errors name the key a user has to fix.
_FIELD_KEYS = {
    "name": "name",
    "description": "description",
    "dim": "formation.dim",
    "formation": "formation",
    "maneuver": "maneuver",
    "alpha_1": "control.follower_gain_ff1",
    "alpha_2": "control.follower_gain_ff3",
    "dt": "simulation.dt",
    "duration": "simulation.duration",
    "integrator": "simulation.integrator",
    "follower_law": "control.follower_law",
    "initial_offsets": "simulation.initial_offsets",
}


#: Largest coordinate or speed, relative to the nominal formation's size, that a scenario may
#: produce: far below float overflow, so simulations and float32 observations stay finite.
MAX_MAGNITUDE = 1e9
#: Most time steps a scenario may take (duration / dt).
MAX_STEPS = 1e9


class _FieldError(ScenarioError):
    """A Scenario field error; the loader re-raises it under the field's TOML key."""

    def __init__(self, field: str, reason: str) -> None:
        super().__init__(f"Scenario.{field} ({_FIELD_KEYS[field]}): {reason}")
        self.field = field
        self.reason = reason


@dataclass(frozen=True, eq=False)
class Scenario:
    r"""A complete, validated experiment: formation, maneuver, follower law, gains, timing.

    Attributes
    ----------
    name, description : str
    dim : {2, 3}
    formation : Formation (2-D) or Formation3D (3-D)
    maneuver : Maneuver (eq. ti) or Maneuver3D (eq. ti1), on that formation
    alpha_1 : float
        Gain of the velocity-based follower law eq. (ff1), > 0.
    alpha_2 : float
        Gain of the relative-position law eq. (ff3)/(vif23), >= 0; Theorem "2df" asks
        ``alpha_2 >= xi (sqrt(2) + delta) m`` (eq. fgh3).
    dt, duration : float
        Step (> 0) and total simulated time (>= the maneuver's end).
    integrator : {"exact", "rk4", "euler"}
    follower_law : {"ff1", "ff3"}
    initial_offsets : ndarray
        ``p(0) - p*(0)``: complex ``(n,)`` in 2-D, real ``(n, 3)`` in 3-D.
    source : str
        Where the scenario was read from.
    """

    name: str
    description: str
    dim: int
    formation: Formation | Formation3D
    maneuver: Maneuver | Maneuver3D
    alpha_1: float
    alpha_2: float
    dt: float
    duration: float
    integrator: str
    follower_law: str
    initial_offsets: np.ndarray
    source: str = "<memory>"

    def __post_init__(self) -> None:
        if self.dim not in (2, 3):
            raise _FieldError("dim", f"must be 2 or 3, got {self.dim!r}")
        want_f, want_m = (Formation, Maneuver) if self.dim == 2 else (Formation3D, Maneuver3D)
        if not isinstance(self.formation, want_f):
            raise _FieldError("formation", f"a {self.dim}-D scenario needs a {want_f.__name__}")
        if not isinstance(self.maneuver, want_m) or self.maneuver.formation is not self.formation:
            raise _FieldError("maneuver", f"must be a {want_m.__name__} on this formation")
        for field, low, strict in (
            ("alpha_1", 0.0, True),
            ("alpha_2", 0.0, False),
            ("dt", 0.0, True),
            ("duration", 0.0, True),
        ):
            v = getattr(self, field)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise _FieldError(field, f"must be a finite number, got {v!r}")
            if (v <= low) if strict else (v < low):
                raise _FieldError(field, f"must be {'>' if strict else '>='} {low:g}, got {v}")
            object.__setattr__(self, field, float(v))
        if self.duration < self.maneuver.end_time:
            raise _FieldError(
                "duration",
                f"{self.duration:g} s is shorter than the maneuver, which ends at "
                f"{self.maneuver.end_time:g} s",
            )
        if self.dt > self.duration:
            raise _FieldError("dt", f"step {self.dt:g} s exceeds the duration {self.duration:g} s")
        if self.integrator not in INTEGRATORS:
            raise _FieldError(
                "integrator", f"unknown {self.integrator!r}; use one of {', '.join(INTEGRATORS)}"
            )
        if self.follower_law not in FOLLOWER_LAWS:
            raise _FieldError(
                "follower_law",
                f"unknown {self.follower_law!r}; use one of {', '.join(FOLLOWER_LAWS)}",
            )
        n = self.formation.n
        off = np.asarray(self.initial_offsets)
        shape = (n,) if self.dim == 2 else (n, 3)
        if (
            off.shape != shape
            or off.dtype.kind not in "iufc"
            or (self.dim == 3 and off.dtype.kind == "c")
        ):
            raise _FieldError(
                "initial_offsets",
                f"must have shape {shape} "
                f"({'complex' if self.dim == 2 else 'real'}), got {off.shape}",
            )
        if not np.all(np.isfinite(off)):
            raise _FieldError("initial_offsets", "has non-finite entries")
        off = off.astype(complex if self.dim == 2 else float)
        off.flags.writeable = False
        object.__setattr__(self, "initial_offsets", off)
        if self.duration / self.dt > MAX_STEPS:
            raise _FieldError(
                "dt",
                f"{self.dt:g} s over {self.duration:g} s would take "
                f"{self.duration / self.dt:.3g} steps (at most {MAX_STEPS:g})",
            )
        self._check_magnitudes()

    def _check_magnitudes(self) -> None:
        """Targets, velocities and initial positions stay far below float overflow.

        A huge but finite value (a scale of 1e308, say) is accepted by every field's own
        check and only overflows later, in a simulation or an env's float32 observations.
        The maneuver is sampled at its segment ends and on a uniform grid.
        """
        nominal = np.asarray(self.formation.r if self.dim == 2 else self.formation.q)
        size = 1.0 + float(np.max(np.abs(nominal - nominal.mean(axis=0))))  # + 1: any units
        bound = MAX_MAGNITUDE * size
        ends = [t for seg in self.maneuver.segments for t in (seg.start, seg.end)]
        ts = np.unique(np.r_[np.linspace(0.0, self.duration, 65), ends])
        with np.errstate(all="ignore"):
            p, v = self.maneuver.targets(ts)
            start = np.asarray(self.initial_positions())
        for name, values in (("maneuver", p), ("maneuver", v), ("initial_offsets", start)):
            values = np.asarray(values)
            if not np.all(np.isfinite(values)) or np.max(np.abs(values)) > bound:
                what = "velocities" if values is v else "positions"
                raise _FieldError(
                    name,
                    f"target {what} reach {np.max(np.abs(values)):.3g}, "
                    f"beyond {bound:.3g} ({MAX_MAGNITUDE:g} x the formation's "
                    "size): a value of the maneuver is too large",
                )

    @property
    def n(self) -> int:
        return self.formation.n

    @property
    def m(self) -> int:
        return self.formation.m

    def initial_positions(self) -> np.ndarray:
        """``p(0) = p*(0) + initial_offsets``: complex ``(n,)`` in 2-D, real ``(n, 3)`` in 3-D."""
        p_star, _ = self.maneuver.targets(0.0)
        return p_star + self.initial_offsets

    def to_toml(self) -> str:
        """This scenario as TOML text that :func:`parse_scenario` reads back unchanged."""
        return _dump(self)


# ---------------------------------------------------------------------- loading
def list_scenarios() -> list[str]:
    """Names of the scenarios shipped in ``cplx_marl.scenarios``, sorted."""
    root = resources.files("cplx_marl.scenarios")
    return sorted(p.name[: -len(".toml")] for p in root.iterdir() if p.name.endswith(".toml"))


def load_scenario(name_or_path: str | os.PathLike[str]) -> Scenario:
    """Load a shipped scenario by name (``"paper_2d"``) or a TOML file by path.

    A file with a ``[formation.random]`` table is a family of scenarios, not one, and is
    refused here; one of its draws, ``"file.toml#seed=S"``, is loaded by
    :func:`cplx_marl.sampler.load_scenario_or_draw` (which the envs use).

    Raises
    ------
    ScenarioError
        The file does not exist or is not valid TOML, or any field is invalid; the message
        starts with the file name and the TOML key path.
    """
    if isinstance(name_or_path, str) and DRAW_MARK in name_or_path:
        raise ScenarioError(
            f"{name_or_path}: a draw of random formations; load it with "
            "cplx_marl.sampler.load_scenario_or_draw"
        )
    text, source = _read_scenario_text(name_or_path)
    if random_table(text, source) is not None:
        raise ScenarioError(
            f"{os.path.basename(source)}: a [formation.random] file describes random "
            f"formations, not one: load one draw as '{source}{DRAW_MARK}seed=S', or give "
            "the file to an env (formation_maneuver_v0.parallel_env, the vector envs), "
            "which draws a new formation at every reset"
        )
    return parse_scenario(text, source=source)


def _read_scenario_text(name_or_path: str | os.PathLike[str]) -> tuple[str, str]:
    """The TOML text and source label of a shipped name or a file path."""
    text: str
    if isinstance(name_or_path, str) and name_or_path in list_scenarios():
        res = resources.files("cplx_marl.scenarios").joinpath(f"{name_or_path}.toml")
        text = res.read_text(encoding="utf-8")
        source = f"<cplx_marl.scenarios>/{name_or_path}.toml"
    else:
        if not isinstance(name_or_path, str | os.PathLike):
            raise ScenarioError(
                f"{name_or_path!r}: a scenario is a shipped name ({', '.join(list_scenarios())}) "
                f"or the path of a TOML file, got a {type(name_or_path).__name__}"
            )
        path = Path(name_or_path)
        if not path.is_file():
            raise ScenarioError(
                f"{name_or_path}: no such scenario file, and not a shipped scenario name "
                f"(shipped: {', '.join(list_scenarios())})"
            )
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError as exc:
            raise ScenarioError(
                f"{path.name}: not a UTF-8 text file (TOML files are UTF-8): byte {exc.start} "
                f"cannot be decoded ({exc.reason}); file {path}"
            ) from None
        except OSError as exc:
            raise ScenarioError(
                f"{path.name}: cannot be read: {exc.strerror or exc}; file {path}"
            ) from None
        source = str(path)
    return text, source


def parse_scenario(text: str, *, source: str = "<string>") -> Scenario:
    """Build a :class:`Scenario` from TOML text; ``source`` prefixes every error message."""
    label = os.path.basename(source) or source
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{label}: not valid TOML: {exc}") from None
    return _Loader(label, source).scenario(data)


class _Loader:
    """Reads the parsed TOML tables, checking keys and types with their key paths."""

    def __init__(self, label: str, source: str) -> None:
        self.label = label
        self.source = source

    def error(self, path: str, message: str) -> ScenarioError:
        return ScenarioError(f"{self.label}: {path}: {message}")

    # -------------------------------------------------------------- primitives
    def table(self, value: Any, path: str, required: set[str], optional: set[str]) -> dict:
        if not isinstance(value, dict):
            raise self.error(path, f"must be a table, got {type(value).__name__}")
        unknown = sorted(set(value) - required - optional)
        if unknown:
            allowed = ", ".join(sorted(required | optional))
            raise self.error(
                f"{path}.{unknown[0]}" if path else unknown[0],
                f"unknown key {unknown[0]!r} (allowed here: {allowed})",
            )
        missing = sorted(required - set(value))
        if missing:
            raise self.error(f"{path}.{missing[0]}" if path else missing[0], "missing key")
        return value

    def number(self, value: Any, path: str) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.error(path, f"must be a number, got {value!r}")
        if not math.isfinite(value):
            raise self.error(path, f"must be finite, got {value!r}")
        return float(value)

    def integer(self, value: Any, path: str) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(path, f"must be an integer, got {value!r}")
        return value

    def string(self, value: Any, path: str) -> str:
        if not isinstance(value, str):
            raise self.error(path, f"must be a string, got {value!r}")
        return value

    def point(self, value: Any, path: str, dim: int) -> list[float]:
        if not isinstance(value, list) or len(value) != dim:
            coords = "[x, y]" if dim == 2 else "[x, y, z]"
            raise self.error(path, f"must be a list {coords} of {dim} numbers, got {value!r}")
        return [self.number(v, f"{path}[{i}]") for i, v in enumerate(value)]

    def points(self, value: Any, path: str, dim: int, counts: tuple[int, ...]) -> np.ndarray:
        if not isinstance(value, list):
            raise self.error(path, f"must be a list of points, got {value!r}")
        if len(value) not in counts:
            want = " or ".join(str(c) for c in counts)
            raise self.error(path, f"must list {want} points, got {len(value)}")
        pts = np.array([self.point(v, f"{path}[{i}]", dim) for i, v in enumerate(value)])
        return pts[:, 0] + 1j * pts[:, 1] if dim == 2 else pts.reshape(len(value), 3)

    # -------------------------------------------------------------- sections
    def scenario(self, data: dict) -> Scenario:
        top = self.table(
            data, "", {"formation", "control", "simulation"}, {"name", "description", "maneuver"}
        )
        stem = os.path.splitext(self.label)[0]
        name = self.string(top.get("name", stem), "name")
        description = self.string(top.get("description", ""), "description")
        formation, dim = self.formation(top["formation"])
        maneuver = self.maneuver(top.get("maneuver", {}), formation, dim)
        control = self.table(
            top["control"],
            "control",
            {"follower_law", "follower_gain_ff1", "follower_gain_ff3"},
            set(),
        )
        sim = self.table(
            top["simulation"], "simulation", {"dt", "duration", "integrator"}, {"initial_offsets"}
        )
        n = formation.n
        offsets = (
            self.points(sim["initial_offsets"], "simulation.initial_offsets", dim, (n,))
            if "initial_offsets" in sim
            else np.zeros((n,) if dim == 2 else (n, 3))
        )
        try:
            return Scenario(
                name=name,
                description=description,
                dim=dim,
                formation=formation,
                maneuver=maneuver,
                alpha_1=self.number(control["follower_gain_ff1"], "control.follower_gain_ff1"),
                alpha_2=self.number(control["follower_gain_ff3"], "control.follower_gain_ff3"),
                dt=self.number(sim["dt"], "simulation.dt"),
                duration=self.number(sim["duration"], "simulation.duration"),
                integrator=self.string(sim["integrator"], "simulation.integrator"),
                follower_law=self.string(control["follower_law"], "control.follower_law"),
                initial_offsets=offsets,
                source=self.source,
            )
        except _FieldError as exc:
            raise self.error(_FIELD_KEYS[exc.field], exc.reason) from None

    def formation(self, value: Any) -> tuple[Formation | Formation3D, int]:
        f = self.table(
            value, "formation", {"dim", "n_leaders", "nominal_positions", "neighbors"}, {"plane"}
        )
        dim = self.integer(f["dim"], "formation.dim")
        if dim not in (2, 3):
            raise self.error("formation.dim", f"must be 2 or 3, got {dim}")
        if "plane" in f and dim == 2:
            raise self.error("formation.plane", "only 3-D formations have a projection plane")
        plane = self.string(f.get("plane", "a"), "formation.plane")
        if plane not in PLANES:
            raise self.error(
                "formation.plane",
                f"unknown plane {plane!r}; use 'a' (yaw, "
                "x + i y), 'b' (pitch, x + i z) or 'c' (roll, y + i z)",
            )
        raw = f["nominal_positions"]
        if not isinstance(raw, list) or not raw:
            raise self.error("formation.nominal_positions", "must be a non-empty list of points")
        nominal = self.points(raw, "formation.nominal_positions", dim, (len(raw),))
        n = len(raw)
        m = self.integer(f["n_leaders"], "formation.n_leaders")
        if not 2 <= m < n:
            raise self.error(
                "formation.n_leaders",
                f"must be at least 2 and less than the {n} agents of nominal_positions, got {m}",
            )
        neighbors = self.neighbors(f["neighbors"], n, m)
        try:
            if dim == 2:
                return Formation(nominal, neighbors, m), dim
            return Formation3D(nominal, neighbors, m, plane=plane), dim
        except FormationError as exc:
            raise self.error("formation", str(exc)) from None

    def neighbors(self, value: Any, n: int, m: int) -> dict[int, tuple[int, int]]:
        path = "formation.neighbors"
        if not isinstance(value, list):
            raise self.error(path, "must be a list of [follower, j, k] index triples")
        out: dict[int, tuple[int, int]] = {}
        for e, entry in enumerate(value):
            where = f"{path}[{e}]"
            if not isinstance(entry, list) or len(entry) != 3:
                raise self.error(where, f"must be [follower, j, k], got {entry!r}")
            i, j, k = (self.integer(x, f"{where}[{c}]") for c, x in enumerate(entry))
            if not m <= i < n:
                raise self.error(
                    f"{where}[0]",
                    f"{i} is not a follower; followers are "
                    f"{m}..{n - 1} (0-based, leaders 0..{m - 1} first)",
                )
            for c, x in ((1, j), (2, k)):
                if not 0 <= x < n:
                    raise self.error(
                        f"{where}[{c}]",
                        f"neighbour {x} of follower {i} is not an agent (0..{n - 1})",
                    )
            if i in out:
                raise self.error(where, f"follower {i} is listed twice")
            out[i] = (j, k)
        missing = sorted(set(range(m, n)) - set(out))
        if missing:
            raise self.error(
                path,
                f"follower {missing[0]} has no [follower, j, k] entry "
                f"(every follower {m}..{n - 1} reads two neighbours)",
            )
        return out

    def maneuver(
        self, value: Any, formation: Formation | Formation3D, dim: int
    ) -> Maneuver | Maneuver3D:
        mv = self.table(
            value,
            "maneuver",
            set(),
            {"translation", "scale", "rotation", "rotation_deg", "shape", "segment"},
        )
        kwargs: dict[str, Any] = {}
        if "translation" in mv:
            b = self.point(mv["translation"], "maneuver.translation", dim)
            kwargs["beta0"] = complex(b[0], b[1]) if dim == 2 else tuple(b)
        if "scale" in mv:
            kwargs["h0"] = self.number(mv["scale"], "maneuver.scale")
            if not kwargs["h0"] > 0:
                raise self.error(
                    "maneuver.scale", f"must be a positive scale h > 0, got {kwargs['h0']}"
                )
        if "rotation" in mv and "rotation_deg" in mv:
            raise self.error(
                "maneuver.rotation_deg", "give rotation (radians) or rotation_deg, not both"
            )
        if "rotation" in mv:
            kwargs["theta0"] = self.number(mv["rotation"], "maneuver.rotation")
        if "rotation_deg" in mv:
            kwargs["theta0"] = math.radians(
                self.number(mv["rotation_deg"], "maneuver.rotation_deg")
            )
        counts = (formation.m, formation.n)
        if "shape" in mv:
            kwargs["s_L0"] = self.points(mv["shape"], "maneuver.shape", dim, counts)
        raw = mv.get("segment", [])
        if not isinstance(raw, list):
            raise self.error("maneuver.segment", "must be an array of tables [[maneuver.segment]]")
        segments = [
            self.segment(s, f"maneuver.segment[{i}]", dim, counts) for i, s in enumerate(raw)
        ]
        try:
            cls = Maneuver if dim == 2 else Maneuver3D
            return cls(formation, segments, **kwargs)
        except FormationError as exc:
            raise self.error("maneuver", str(exc)) from None

    def segment(self, value: Any, path: str, dim: int, counts: tuple[int, ...]) -> Segment:
        s = self.table(value, path, {"kind", "start", "end"}, {"to", "to_deg"})
        kind = self.string(s["kind"], f"{path}.kind")
        if kind not in SEGMENT_KINDS:
            raise self.error(
                f"{path}.kind", f"unknown kind {kind!r}; use one of {', '.join(SEGMENT_KINDS)}"
            )
        if kind == "rotation":
            if ("to" in s) == ("to_deg" in s):
                raise self.error(
                    path, "a rotation needs exactly one of `to` (radians) or `to_deg` (degrees)"
                )
            to: Any = (
                self.number(s["to"], f"{path}.to")
                if "to" in s
                else math.radians(self.number(s["to_deg"], f"{path}.to_deg"))
            )
        else:
            if "to_deg" in s:
                raise self.error(f"{path}.to_deg", f"only rotations take to_deg, not {kind}")
            if "to" not in s:
                raise self.error(f"{path}.to", "missing key")
            if kind == "translation":
                b = self.point(s["to"], f"{path}.to", dim)
                to = complex(b[0], b[1]) if dim == 2 else tuple(b)
            elif kind == "scale":
                to = self.number(s["to"], f"{path}.to")
            else:
                to = self.points(s["to"], f"{path}.to", dim, counts)
        try:
            return Segment(
                kind,
                self.number(s["start"], f"{path}.start"),
                self.number(s["end"], f"{path}.end"),
                to,
            )
        except FormationError as exc:
            raise self.error(path, str(exc)) from None


def _toml_string(s: str) -> str:
    # JSON string escapes are valid TOML basic-string escapes (ensure_ascii=False keeps
    # non-ASCII characters literal, avoiding surrogate escapes that TOML forbids).
    return json.dumps(s, ensure_ascii=False)


def _num(x: float) -> str:
    # repr is the shortest text that reads back as the same float, and valid TOML.
    return repr(float(x))


def _pt(values) -> str:
    return "[" + ", ".join(_num(v) for v in values) + "]"


def _pts_2d(z) -> str:
    return "[" + ", ".join(_pt((c.real, c.imag)) for c in np.asarray(z, dtype=complex)) + "]"


def _pts_3d(a) -> str:
    return "[" + ", ".join(_pt(row) for row in np.asarray(a, dtype=float)) + "]"


def _dump(sc: Scenario) -> str:
    """TOML text for a scenario, in the layout of docs/scenario-format.md."""
    F, M, dim = sc.formation, sc.maneuver, sc.dim
    pts = _pts_2d if dim == 2 else _pts_3d
    nominal = F.r if dim == 2 else F.q
    nbr = F.neighbors if dim == 2 else F.xy.neighbors
    triples = ", ".join(f"[{F.m + g}, {int(j)}, {int(k)}]" for g, (j, k) in enumerate(nbr))
    out = [
        f"name = {_toml_string(sc.name)}",
        f"description = {_toml_string(sc.description)}",
        "",
        "[formation]",
        f"dim = {dim}",
        f"n_leaders = {F.m}",
        f"nominal_positions = {pts(nominal)}",
        f"neighbors = [{triples}]",
    ]
    if dim == 3:
        out.append(f"plane = {_toml_string(F.plane)}")
    out += [
        "",
        "[control]",
        f"follower_law = {_toml_string(sc.follower_law)}",
        f"follower_gain_ff1 = {_num(sc.alpha_1)}",
        f"follower_gain_ff3 = {_num(sc.alpha_2)}",
        "",
        "[simulation]",
        f"dt = {_num(sc.dt)}",
        f"duration = {_num(sc.duration)}",
        f"integrator = {_toml_string(sc.integrator)}",
        f"initial_offsets = {pts(sc.initial_offsets)}",
        "",
        "[maneuver]",
        "translation = " + (_pt((M.beta0.real, M.beta0.imag)) if dim == 2 else _pt(M.beta0)),
        f"scale = {_num(M.h0)}",
        f"rotation = {_num(M.theta0)}",
        f"shape = {pts(M.s_L0)}",
    ]
    for seg in M.segments:
        to = seg.to
        if seg.kind == "translation":
            text = _pt((to.real, to.imag)) if isinstance(to, complex) else _pt(to)
        elif seg.kind == "shape":
            text = pts(to)
        else:
            text = _num(to)
        out += [
            "",
            "[[maneuver.segment]]",
            f"kind = {_toml_string(seg.kind)}",
            f"start = {_num(seg.start)}",
            f"end = {_num(seg.end)}",
            f"to = {text}",
        ]
    return "\n".join(out) + "\n"


# ---------------------------------------------------------------------- random formations
#: Separates a random-formation file from the draw it names: ``"file.toml#seed=S"``.
DRAW_MARK = "#"


def random_table(text: str, source: str) -> dict | None:
    """The parsed TOML of a ``[formation.random]`` file, or None for a fixed scenario.

    Checks the file's structure (only ``name``, ``description`` and ``[formation.random]``);
    :func:`cplx_marl.sampler.load_random_formations` checks the table's keys.
    """
    label = os.path.basename(source) or source
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{label}: not valid TOML: {exc}") from None
    formation = data.get("formation")
    if not isinstance(formation, dict) or "random" not in formation:
        return None
    loader = _Loader(label, source)
    loader.table(data, "", {"formation"}, {"name", "description"})
    loader.table(formation, "formation", {"random"}, set())
    if not isinstance(formation["random"], dict):
        raise loader.error("formation.random", "must be a table")
    loader.string(data.get("name", ""), "name")
    loader.string(data.get("description", ""), "description")
    return data


def read_scenario_text(name_or_path: str | os.PathLike[str]) -> tuple[str, str]:
    """The TOML text and source (file path or shipped label) of a scenario name or path."""
    return _read_scenario_text(name_or_path)
