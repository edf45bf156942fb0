r"""3-D formations: a complex planar part and a real height part (Section "3dp").

A 3-D position is ``rho_i = [p_i, tau_i]`` with ``p_i = x_i + i y_i`` and ``tau_i = z_i``
(eq. comp3). The planar part uses the complex weights ``W_f`` and the height part the real
weights ``M_f`` (eq. loi1), both on the same graph. The three projections of eq. (oliu)
let the formation turn about any axis by switching weight sets (Section "pitch"):

=====  ==========  ========  ==============
plane  complex     height    rotation angle
=====  ==========  ========  ==============
``a``  x + i y     z         yaw (theta_xy)
``b``  x + i z     y         pitch (theta_xz)
``c``  y + i z     x         roll (theta_yz)
=====  ==========  ========  ==============

Each projection is validated on its own; with the paper's own ``[r, eps]`` the pitch and roll
planes are not usable (docs/paper-notes.md#plane-switching), and the error says which plane and why.
"""

from __future__ import annotations

from collections.abc import Mapping
from functools import cached_property

import numpy as np

from .errors import FormationError
from .formation import MAX_CONDITION, AxisFormation, Formation
from .graph import NeighborMap, as_index

#: Plane name -> (index of the real axis, index of the imaginary axis, index of the height axis).
PLANES: dict[str, tuple[int, int, int]] = {"a": (0, 1, 2), "b": (0, 2, 1), "c": (1, 2, 0)}
PLANE_NAMES = {
    "a": "yaw plane a (x + i y, height z)",
    "b": "pitch plane b (x + i z, height y)",
    "c": "roll plane c (y + i z, height x)",
}


def to_plane(xyz: np.ndarray, plane: str) -> tuple[np.ndarray, np.ndarray]:
    """Split real ``(..., n, 3)`` positions into the plane's complex part and its height."""
    a, b, c = _axes(plane)
    return xyz[..., a] + 1j * xyz[..., b], np.ascontiguousarray(xyz[..., c])


def from_plane(p: np.ndarray, tau: np.ndarray, plane: str) -> np.ndarray:
    """Inverse of :func:`to_plane`: complex and height parts ``(..., n)`` to ``(..., n, 3)``."""
    a, b, c = _axes(plane)
    out = np.empty((*p.shape, 3))
    out[..., a] = p.real
    out[..., b] = p.imag
    out[..., c] = tau
    return out


def real_xyz(xyz: np.ndarray, name: str = "positions") -> np.ndarray:
    """``xyz`` as a float array; FormationError if it is complex with a non-zero imaginary
    part (3-D positions are real x, y, z) or not numeric. Cheap: a dtype test."""
    try:
        a = np.asarray(xyz)
    except (TypeError, ValueError, OverflowError) as exc:
        raise FormationError(f"{name} is not an array of numbers: {exc}") from None
    if np.iscomplexobj(a):
        if np.any(a.imag != 0):
            raise FormationError(
                f"{name} is complex with a non-zero imaginary part; 3-D positions are real "
                "(..., n, 3) arrays of x, y, z"
            )
        a = a.real
    if a.dtype.kind not in "biufO":
        raise FormationError(f"{name} must be real numbers, got an array of dtype {a.dtype}")
    try:
        return np.asarray(a, dtype=float)
    except (TypeError, ValueError, OverflowError) as exc:
        raise FormationError(
            f"{name} must be real numbers representable as float64: {exc}"
        ) from None


def _axes(plane: str) -> tuple[int, int, int]:
    try:
        return PLANES[plane]
    except KeyError:
        raise FormationError(
            f"unknown plane {plane!r}; use 'a' (yaw), 'b' (pitch), 'c' (roll)"
        ) from None


class Formation3D:
    r"""A 3-D nominal formation ``(G, [r, epsilon])`` (Section "3dp"), in one projection plane.

    Parameters
    ----------
    nominal_xyz : real array, shape ``(n, 3)``
        Nominal positions q, leaders first.
    neighbors, n_leaders
        As for :class:`~cplx_marl.Formation`; the same graph serves both channels.
    plane : {"a", "b", "c"}
        Projection of eq. (oliu) used as the complex plane; "a" (x + i y, height z) is the
        paper's default.

    Attributes
    ----------
    xy : Formation
        The complex part (for plane "a", the X-Y plane): ``W_f, W_fl, W_ff``.
    z : AxisFormation
        The real height part: ``M_f, M_fl, M_ff`` (also exposed directly).

    Raises
    ------
    FormationError
        If either channel is not localizable (Definition of a localizable 3-D formation);
        the message names the plane, the channel and the follower.
    """

    def __init__(
        self,
        nominal_xyz: np.ndarray,
        neighbors: NeighborMap,
        n_leaders: int,
        *,
        plane: str = "a",
        sparse: bool | None = None,
        max_condition: float = MAX_CONDITION,
    ) -> None:
        q = real_xyz(nominal_xyz, "nominal_xyz")
        if q.ndim != 2 or q.shape[1] != 3:
            raise FormationError(f"nominal_xyz must have shape (n, 3), got {q.shape}")
        self.q = q
        self.plane = plane
        if not isinstance(neighbors, Mapping):
            raise FormationError(
                "neighbors must be a mapping follower index -> (j, k), e.g. {3: (1, 2), ...}; "
                f"got a {type(neighbors).__name__}"
            )
        self.neighbors_map = dict(neighbors)
        self.n_leaders = as_index(n_leaders, "n_leaders")
        self._sparse = sparse
        self._max_condition = max_condition
        name = PLANE_NAMES[plane] if plane in PLANE_NAMES else plane
        r, eps = to_plane(q, plane)
        self.xy = Formation(
            r,
            neighbors,
            n_leaders,
            sparse=sparse,
            max_condition=max_condition,
            label=f"{name}, complex part",
        )
        self.z = AxisFormation(
            eps,
            neighbors,
            n_leaders,
            sparse=sparse,
            max_condition=max_condition,
            label=f"{name}, height part",
            symbol="xyz"[_axes(plane)[2]],
        )

    @property
    def n(self) -> int:
        return self.xy.n

    @property
    def m(self) -> int:
        return self.xy.m

    @property
    def n_f(self) -> int:
        return self.xy.n_f

    @property
    def M_f(self) -> np.ndarray:
        """Real height weights M_f, shape ``(n_f, n)`` (eq. loi1)."""
        return self.z.W_f

    @property
    def M_fl(self) -> np.ndarray:
        return self.z.W_fl

    @property
    def M_ff(self) -> np.ndarray:
        return self.z.W_ff

    @cached_property
    def xi_u(self) -> float:
        r"""xi_u = max(max |W_ff^{-1}W_fl|, max |M_ff^{-1}M_fl|), Theorem "3df"."""
        return max(self.xy.xi, self.z.xi)

    def split(self, xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Real ``(..., n, 3)`` positions -> (complex planar ``(..., n)``, heights ``(..., n)``)."""
        return to_plane(real_xyz(xyz), self.plane)

    def join(self, p: np.ndarray, tau: np.ndarray) -> np.ndarray:
        return from_plane(p, tau, self.plane)

    def follower_targets(self, xyz_L: np.ndarray) -> np.ndarray:
        r"""Follower positions implied by the leaders, eq. (re1), batched over ``(..., m, 3)``."""
        p_L, tau_L = self.split(xyz_L)
        return self.join(self.xy.follower_targets(p_L), self.z.follower_targets(tau_L))

    def in_plane(self, plane: str) -> Formation3D:
        """The same nominal formation and graph projected on another plane (eq. oliu).

        Raises a FormationError naming the plane if that projection is not localizable.
        """
        if plane == self.plane:
            return self
        return Formation3D(
            self.q,
            self.neighbors_map,
            self.n_leaders,
            plane=plane,
            sparse=self._sparse,
            max_condition=self._max_condition,
        )

    def usable_planes(self) -> dict[str, str | None]:
        """For each plane, ``None`` if it is localizable, else the reason it is not."""
        out: dict[str, str | None] = {}
        for plane in PLANES:
            try:
                self.in_plane(plane)
            except FormationError as exc:
                out[plane] = str(exc)
            else:
                out[plane] = None
        return out
