"""Task spaces: which coordinates of a world twist ``[v; omega]`` a scenario controls.

A spatial task keeps all six; the planar task of the paper's experiment keeps
``(x, z, pitch)``, i.e. ``(v_x, v_z, omega_y)``. Every 6-D quantity (grasp
Jacobians, load distribution, object terms) is computed once in 6-D and
projected with the selection matrix ``P`` (k x 6), so planar and spatial
scenarios share all code. The projection is exact for motions that stay in
the plane: every 6-D operator used maps the planar subspace into itself.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["TaskSpace", "SPATIAL", "PLANAR_XZ_PITCH"]

_NAMES = ("x", "y", "z", "roll", "pitch", "yaw")


@dataclass(frozen=True)
class TaskSpace:
    """Selected rows ``rows`` of a ``[linear; angular]`` twist (indices into 0..5)."""

    name: str
    rows: tuple[int, ...]
    P: np.ndarray = field(init=False, repr=False, compare=False)
    _r: np.ndarray = field(init=False, repr=False, compare=False)
    _rr: tuple[np.ndarray, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        P = np.zeros((len(self.rows), 6))
        P[np.arange(len(self.rows)), list(self.rows)] = 1.0
        P.setflags(write=False)
        object.__setattr__(self, "P", P)
        # Index arrays built once: np.ix_ on every call costs more than the product.
        r = np.asarray(self.rows)
        object.__setattr__(self, "_r", r)
        object.__setattr__(self, "_rr", np.ix_(r, r))

    @property
    def dim(self) -> int:
        return len(self.rows)

    @property
    def is_spatial(self) -> bool:
        return self.dim == 6

    @property
    def coordinate_names(self) -> tuple[str, ...]:
        return tuple(_NAMES[r] for r in self.rows)

    def vec(self, x6: np.ndarray) -> np.ndarray:
        """Project a 6-vector (twist, wrench) onto the task coordinates."""
        return np.asarray(x6)[self._r]

    def lift(self, xk: np.ndarray) -> np.ndarray:
        """Embed task coordinates back into a 6-vector (zeros elsewhere)."""
        out = np.zeros(6)
        out[self._r] = xk
        return out

    def mat(self, A6: np.ndarray) -> np.ndarray:
        """``P A P^T`` for a 6x6 operator."""
        return np.asarray(A6)[self._rr]

    def rows_of(self, A: np.ndarray) -> np.ndarray:
        """``P A`` for a 6 x n matrix (e.g. a Jacobian)."""
        return np.asarray(A)[self._r, :]


SPATIAL = TaskSpace("spatial", (0, 1, 2, 3, 4, 5))
PLANAR_XZ_PITCH = TaskSpace("planar_xz_pitch", (0, 2, 4))
