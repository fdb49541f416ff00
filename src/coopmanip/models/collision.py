"""Collision geometry of the arms and the object, and distances between them (coal).

Each arm's collision bodies come from its URDF's ``<collision>`` elements
(``pin.buildGeomFromUrdf``, meshes found through the robot's package
folders), reduced like the kinematic model when joints are locked, and
placed with the arm's base ``X_WB`` (already folded into the arm's model).
Meshes are replaced by their convex hulls: GJK on hulls is fast and a hull
contains the mesh, so distances are conservative (never larger than the
meshes' own). The object is a coal box of the object's ``size`` centred on
the object frame ``O``.

Units: m. Frames: every placement is in the world frame ``W``.

A pair closer than a clearance margin (``coopmanip check``: ``[check]
collision_margin``, 1 cm by default, room for tracking errors) is a close
approach; only bodies that touch or overlap (:attr:`Clearance.contact`)
collide.

Pairs that are checked (:func:`scene_clearances`):

* arm-arm: every body of one arm against every body of another (bases included:
  two base links closer than the margin are footprints that overlap);
* arm-object: every body of an arm against the box, **except** the bodies
  rigidly attached to the end-effector's parent joint (UR: ``wrist_3_link``,
  ``ee_link``; Panda: ``panda_link7``, the hand and the fingers). Those hold
  the object: the tool flange or the fingers touch it at the grasp by
  construction (distance 0), and the grasp contact is not modelled.

Not checked: an arm against itself (adjacent links touch in every URDF) and
against the floor.
"""

from __future__ import annotations

import functools
import itertools
import logging
from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin

from .arm import ArmModel
from .robots import package_search_dirs, urdf_geometry

__all__ = ["Body", "ArmGeometry", "arm_geometry", "object_body", "Clearance", "scene_clearances", "body_distance"]

log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class Body:
    """One convex collision body: ``geometry`` placed at ``oMi[joint] * placement``.

    ``center``, ``radius``: a bounding sphere in the body's own frame (m), for
    the broad phase.
    """

    name: str
    joint: int
    geometry: coal.CollisionGeometry
    placement: pin.SE3
    center: np.ndarray
    radius: float


@dataclass(frozen=True, eq=False)
class ArmGeometry:
    """The collision bodies of one placed arm; ``holding``: indices of the bodies on the
    end-effector's parent joint (excluded from arm-object checks)."""

    arm: ArmModel
    bodies: tuple[Body, ...]
    holding: frozenset[int]

    def placements(self, data: pin.Data, q: np.ndarray) -> list[pin.SE3]:
        """World placements of the bodies at ``q`` (``data``: scratch for ``arm.model``)."""
        pin.forwardKinematics(self.arm.model, data, q)
        return [data.oMi[b.joint] * b.placement for b in self.bodies]


def _sphere(geom: coal.CollisionGeometry) -> tuple[np.ndarray, float]:
    geom.computeLocalAABB()
    box = geom.aabb_local
    lo, hi = np.array(box.min_), np.array(box.max_)
    return 0.5 * (lo + hi), float(0.5 * np.linalg.norm(hi - lo))


def _convex(geom: coal.CollisionGeometry) -> coal.CollisionGeometry:
    """The convex hull of a mesh (other shapes unchanged)."""
    if isinstance(geom, coal.BVHModelBase):
        # Qhull's hull ("Qt": triangulated facets) carries the vertex neighbours that coal's
        # support function climbs; buildConvexRepresentation's points-of-the-mesh do not, and
        # GJK then stops on a wrong vertex (1.5 cm too far for a UR5 base at 0.5 m).
        geom.buildConvexHull(True, "Qt")
        if geom.convex is not None:
            return geom.convex
    return geom


@functools.lru_cache(maxsize=32)
def _unplaced_bodies(urdf: str, locked: tuple[str, ...], package_dirs: tuple[str, ...]) -> tuple:
    """``(name, joint, geometry, placement)`` per collision object of the robot at the origin."""
    _, geom = urdf_geometry(urdf, locked, package_dirs, pin.GeometryType.COLLISION)
    out = []
    for o in geom.geometryObjects:
        out.append((o.name, int(o.parentJoint), _convex(o.geometry), o.placement.copy()))
    return tuple(out)


def arm_geometry(arm: ArmModel) -> ArmGeometry:
    """The collision bodies of ``arm`` (none when its URDF has no ``<collision>`` element).

    Raises ``ValueError`` when a collision mesh cannot be found.
    """
    desc = arm.description
    raw = _unplaced_bodies(str(desc.urdf), tuple(desc.locked_joints), package_search_dirs(desc))
    bodies = []
    for name, joint, g, placement in raw:
        X = arm.X_WB * placement if joint == 0 else placement
        c, r = _sphere(g)
        base, _, k = name.rpartition("_")  # pinocchio names the k-th collision object of a link "link_k"
        bodies.append(Body(base if k.isdigit() and base else name, joint, g, X, c, r))
    ee_joint = arm.model.frames[arm.ee_frame_id].parentJoint
    holding = frozenset(k for k, b in enumerate(bodies) if b.joint == ee_joint and ee_joint != 0)
    return ArmGeometry(arm, tuple(bodies), holding)


def object_body(size: tuple[float, float, float]) -> Body:
    """The object as a box of edge lengths ``size`` (m) centred on the object frame."""
    g = coal.Box(*(float(s) for s in size))
    c, r = _sphere(g)
    return Body("object", 0, g, pin.SE3.Identity(), c, r)


_REQ = coal.DistanceRequest()


def body_distance(a: Body, Xa: pin.SE3, b: Body, Xb: pin.SE3) -> float:
    """Distance (m) between two placed bodies; negative: penetration depth."""
    res = coal.DistanceResult()
    return float(
        coal.distance(
            a.geometry,
            coal.Transform3s(Xa.rotation, Xa.translation),
            b.geometry,
            coal.Transform3s(Xb.rotation, Xb.translation),
            _REQ,
            res,
        )
    )


def _lower_bound(a: Body, Xa: pin.SE3, b: Body, Xb: pin.SE3) -> float:
    """Bounding-sphere lower bound of the distance (m)."""
    return float(np.linalg.norm(Xa.act(a.center) - Xb.act(b.center))) - a.radius - b.radius


@dataclass(frozen=True)
class Clearance:
    """The smallest distance of one pair of bodies: ``first`` / ``second`` are
    ``(arm index or -1 for the object, body name)``; ``distance`` in m (negative:
    penetration), at ``time`` (s); ``static``: both bodies fixed (bases)."""

    first: tuple[int, str]
    second: tuple[int, str]
    distance: float
    time: float
    static: bool = False

    @property
    def contact(self) -> bool:
        """The bodies touch or overlap (distance <= 0): a collision. A positive distance below a
        clearance margin is a close approach, not a collision."""
        return self.distance <= 0.0

    def separation(self) -> str:
        """The distance in words, in mm resolution: ``"0.006 m apart"``, ``"touching"`` or
        ``"overlapping by 0.004 m"`` (convex hulls: the meshes are at least that far apart)."""
        if self.distance > 0:
            return f"{self.distance:.3f} m apart"
        if self.distance > -5e-4:
            return "touching"
        return f"overlapping by {-self.distance:.3f} m"


def scene_clearances(
    geoms: list[ArmGeometry],
    obj: Body | None,
    times: np.ndarray,
    qs: list[list[np.ndarray]],
    X_WO: list[pin.SE3],
    margin: float,
) -> list[Clearance]:
    """The pairs of bodies that come closer than ``margin`` (m) at one of the samples.

    ``qs[k][i]``: configuration of arm ``i`` at ``times[k]``; ``X_WO[k]``: object pose.
    For each such pair, the smallest distance and its time; sorted by distance.
    Pairs whose bounding spheres stay ``margin`` apart are not computed.
    """
    datas = [g.arm.model.createData() for g in geoms]
    worst: dict[tuple, Clearance] = {}

    def note(key, first, second, d, t, static=False):
        if d < margin and (key not in worst or d < worst[key].distance):
            worst[key] = Clearance(first, second, d, float(t), static)

    # bases (bodies on the universe joint) do not move: once
    for (i, gi), (j, gj) in itertools.combinations(enumerate(geoms), 2):
        for (ka, a), (kb, b) in itertools.product(enumerate(gi.bodies), enumerate(gj.bodies)):
            if a.joint == 0 and b.joint == 0 and _lower_bound(a, a.placement, b, b.placement) < margin:
                d = body_distance(a, a.placement, b, b.placement)
                note((i, ka, j, kb), (i, a.name), (j, b.name), d, times[0], True)
    for k, t in enumerate(times):
        Xs = [g.placements(d, qs[k][i]) for i, (g, d) in enumerate(zip(geoms, datas))]
        for (i, gi), (j, gj) in itertools.combinations(enumerate(geoms), 2):
            for (ia, a), (ib, b) in itertools.product(enumerate(gi.bodies), enumerate(gj.bodies)):
                if a.joint == 0 and b.joint == 0:
                    continue
                Xa, Xb = Xs[i][ia], Xs[j][ib]
                if _lower_bound(a, Xa, b, Xb) < margin:
                    note((i, ia, j, ib), (i, a.name), (j, b.name), body_distance(a, Xa, b, Xb), t)
        if obj is None:
            continue
        for i, g in enumerate(geoms):
            for ia, a in enumerate(g.bodies):
                if ia in g.holding:
                    continue
                Xa = Xs[i][ia]
                if _lower_bound(a, Xa, obj, X_WO[k]) < margin:
                    note((i, ia, -1), (i, a.name), (-1, "object"), body_distance(a, Xa, obj, X_WO[k]), t)
    return sorted(worst.values(), key=lambda c: c.distance)
