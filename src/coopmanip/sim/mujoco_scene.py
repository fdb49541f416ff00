"""MuJoCo as a second, independent engine for the plant's scene.

:func:`build_mujoco` rebuilds the :class:`~coopmanip.sim.plant.PlantModel`
(N arms + free-flying object + one 6-D weld per grasp) as a MuJoCo model with
``mujoco.MjSpec``, walking the Pinocchio kinematic tree: one MuJoCo body per
Pinocchio joint, placed like the joint relative to its parent joint, carrying
that joint's hinge and the Pinocchio body inertia. Nothing is read from the
URDFs again, so the two engines share only the Pinocchio model and differ in
every algorithm (kinematics, CRBA, constraint solver, integrator).

Conventions at the boundary (the only places where the two state layouts meet
are :func:`set_state`, :func:`get_state` and :func:`accelerations`):

* plant ``q`` = arm joint angles (rad), then the object ``[p_WO (m), quat x,y,z,w]``;
  plant ``v`` = arm joint rates (rad/s), then the object's *body* twist
  ``[R^T pdot_O; R^T omega_O]`` (m/s, rad/s, object axes).
* MuJoCo free joint (MuJoCo 4.0 docs, Overview > "The semantics of free
  joints"): ``qpos = [p_WO, quat w,x,y,z]`` in world, ``qvel = [pdot_O in
  WORLD axes; omega_O in LOCAL body axes]``; accelerations live in the same
  space (``qacc = [pddot_O world; omegadot_O local]``). Quaternion reordering
  goes through :mod:`coopmanip.conventions`.

Constraint model. MuJoCo constraints are soft: for a weld with constant
impedance ``d`` the constrained acceleration in constraint space is
``a_c = d a_ref + (1 - d) a_u`` (approximately, with the diagonal regularizer
``R = (1 - d)/d * diag(A_hat)``), ``a_ref = -b J v - k r``. We pick

* ``solimp = (0.9999, 0.9999, 0.001, 0.5, 2)``: constant impedance at
  MuJoCo's ceiling ``mjMAXIMP = 0.9999``, i.e. ``(1 - d)/d = 1e-4``: the
  grasp force is the rigid one up to a relative error of order 1e-4 (times
  the conditioning of ``J M^-1 J^T``); the Pinocchio plant uses exact
  (proximal, mu = 0) rigid constraints.
* ``solref = (2 * timestep, 1)``: time constant at the smallest value MuJoCo
  accepts without disabling ``refsafe`` (it clamps ``timeconst`` to two steps
  for stability), critically damped. With ``d ~ 1`` the error dynamics are
  ``r'' + b r' + k r = 0``, ``b = 2/timeconst``, ``k = 1/timeconst^2``:
  a double pole at ``-1/timeconst`` (-500 1/s at 1 ms), inside the RK4
  stability region (``|lambda h| = 0.5``).

What the softness does to the dynamics (verified in
``tests/sim/test_mujoco_scene.py``): in constraint space MuJoCo gives
``J vdot + Jdot v = a_ref - R f`` (``R = efc_R``, ``f = efc_force``), so the
rigid-constraint accelerations are missed by ``da = M^-1 J^T A^+ (a_ref - R f)``,
``A = J M^-1 J^T``. That error lies entirely in the constraint-normal
directions (the M-orthogonal projector onto ``ker J`` annihilates it): the
motion *along* the closed-chain manifold is unaffected, the welds only
"breathe" by about ``|R f| timeconst^2`` (~6e-8 m on the falling four-UR5
chain). In relative terms ``|da| / |a|`` is of order ``max(R_ii / A_ii) cond(A)``
(``R_ii / A_ii`` is 1e-4 at ``qpos0`` and up to 1e-3 elsewhere): 0.5-3 % for
the four-UR5 chain, 7-30 % for the two planar WidowX arms (light links and
redundant out-of-plane constraints make ``A`` badly scaled), depending on the
torques, while the object trajectories of the two engines stay within 1e-7 m.
``R`` uses MuJoCo's diagonal estimate of ``A`` at ``qpos0`` and is constant
in time for constant impedance. ``a_ref`` also carries the weld spring
``-k r`` on any closure residual: with ``k = 2.5e5 1/s^2`` a 1e-13 m IK
residual already gives 2.5e-8 m/s^2.

``Jdot v``: MuJoCo >= 3.8 adds it to the reference acceleration of connect
and weld constraints (``efc_aref = -Jdot v`` at a closed, resting-error
state); older documentation says it is omitted. Without it the welds would
drift by ``|Jdot v| / k`` (~2e-5 m on the falling four-UR5 chain).

Integrator: RK4. The scene has no actuators and at most light joint
damping, so ``implicitfast`` (implicit only in damping/actuator velocity
terms) would essentially reduce to semi-implicit Euler, first order; RK4 is
fourth order (also for free-joint orientations since MuJoCo 4.0) and is the
scheme the Pinocchio plant is stepped with in the cross-engine comparisons.

Joint friction. The plant's viscous friction ``-b qdot`` is, with
``viscous_friction=True``, MuJoCo's joint damping (``dof_damping = b``): a
passive force MuJoCo re-evaluates at every RK4 stage, as the plant re-evaluates
its friction, so the two models are the same. The plant's smoothed Coulomb
friction ``-c tanh(qdot / eps)`` has no MuJoCo counterpart (``frictionloss``
is a soft dry-friction constraint, a different law) and is refused.

Applied forces (:func:`apply_forces`). Arm torques go into ``qfrc_applied`` of
the hinges. An object wrench ``[F; n_O]`` (world axes, moment about ``O``) goes
into ``qfrc_applied`` of the free joint, whose generalized force is the power
conjugate of its ``qvel``: ``[F (world); R^T n_O (body axes)]``, about the
body origin ``O`` (``alignfree`` is off). ``xfrc_applied`` is not used: MuJoCo
applies it at the body's centre of mass, which is ``O`` only for a centred
object.

Grasp wrenches (:func:`grasp_wrenches`). Weld ``i``'s generalized constraint
force is ``J_i^T f_i`` (its rows of ``efc_J`` and ``efc_force``); the free
joint's part of it is the weld's wrench on the object, ``[F (world);
R^T n_O]`` by the same power argument. This is exact for MuJoCo's soft weld
(it is the force MuJoCo applies); it differs from the rigid plant's grasp
wrench by the softness (relative error of order ``R_ii / A_ii``, see above).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import pinocchio as pin

from ..conventions import (
    cross,
    matrix_from_quat,
    quat_from_mujoco,
    quat_to_mujoco,
    quat_wxyz_from_xyzw,
    quat_xyzw_from_wxyz,
)
from .plant import PlantModel

__all__ = [
    "MujocoScene",
    "WELD_SOLIMP",
    "weld_solref",
    "build_mujoco",
    "VISUAL_GROUP",
    "set_state",
    "get_state",
    "accelerations",
    "apply_forces",
    "grasp_wrenches",
]

#: Constant impedance at MuJoCo's maximum (``mjMAXIMP``): the stiffest weld MuJoCo offers.
WELD_SOLIMP = (0.9999, 0.9999, 0.001, 0.5, 2.0)


def weld_solref(timestep: float) -> tuple[float, float]:
    """``(timeconst, dampratio)`` of the grasp welds: two time steps (s), critically damped."""
    return (2.0 * float(timestep), 1.0)


_REVOLUTE_AXES = {
    "JointModelRX": np.array([1.0, 0.0, 0.0]),
    "JointModelRY": np.array([0.0, 1.0, 0.0]),
    "JointModelRZ": np.array([0.0, 0.0, 1.0]),
}


@dataclass(frozen=True, eq=False)
class MujocoScene:
    """A compiled MuJoCo model of a plant, with the maps between the two state layouts.

    ``qpos[mj_q] = q[plant_q]`` and ``qvel[mj_v] = v[plant_v]`` for every arm
    (hinge) coordinate; the object's free joint occupies
    ``qpos[obj_qpos:obj_qpos + 7]`` and ``qvel[obj_dof:obj_dof + 6]``.
    ``body_of_joint[j]`` is the MuJoCo body id of Pinocchio joint ``j``
    (``0`` = universe/world); ``welds[i]`` the equality id of grasp ``i``.
    """

    model: mujoco.MjModel
    plant_q: np.ndarray
    plant_v: np.ndarray
    mj_q: np.ndarray
    mj_v: np.ndarray
    obj_qpos: int
    obj_dof: int
    obj_body: int
    object_q: slice
    object_v: slice
    body_of_joint: np.ndarray
    welds: np.ndarray
    plant_nq: int
    plant_nv: int
    #: the spec ``model`` was compiled from (``to_xml``, keyframes: :func:`coopmanip.app.export`)
    spec: mujoco.MjSpec | None = None
    #: geom id of the object's visual box (-1 without visuals)
    object_geom: int = -1

    def create_data(self) -> mujoco.MjData:
        return mujoco.MjData(self.model)


def _hinge_axis(jm) -> np.ndarray:
    name = jm.shortname()
    if name in _REVOLUTE_AXES:
        return _REVOLUTE_AXES[name]
    if name == "JointModelRevoluteUnaligned":
        # model.joints holds the generic JointModel variant; the axis lives on the concrete type.
        concrete = jm.extract() if hasattr(jm, "extract") else jm
        axis = np.asarray(concrete.axis, dtype=float).copy()
        return axis / np.linalg.norm(axis)
    raise ValueError(
        f"build_mujoco: Pinocchio joint type {name} is not supported (only JointModelRX/RY/RZ, "
        "JointModelRevoluteUnaligned and the object's free-flyer)"
    )


def _quat_wxyz(R: np.ndarray) -> np.ndarray:
    # pin.Quaternion(R).coeffs() is x,y,z,w; the reordering lives in conventions.
    return quat_to_mujoco(quat_wxyz_from_xyzw(pin.Quaternion(np.asarray(R)).coeffs()))


def _set_inertia(body, I: pin.Inertia) -> None:
    """Pinocchio body inertia (mass kg, lever m and rotational inertia kg m^2 about the
    centre of mass, both in joint axes) onto a MuJoCo body whose frame is that joint frame."""
    body.explicitinertial = True
    body.mass = float(I.mass)
    body.ipos = np.array(I.lever, dtype=float)
    Ic = np.array(I.inertia, dtype=float)
    # fullinertia order: Ixx, Iyy, Izz, Ixy, Ixz, Iyz (body axes, about the COM);
    # the compiler diagonalizes it and sets the inertial frame orientation.
    body.fullinertia = np.array([Ic[0, 0], Ic[1, 1], Ic[2, 2], Ic[0, 1], Ic[0, 2], Ic[1, 2]])


def _check_supported(plant: PlantModel, timestep: float, viscous_friction: bool) -> None:
    """Refuse what the MuJoCo scene cannot model as the plant does (see :func:`build_mujoco`)."""
    if timestep <= 0:
        raise ValueError("build_mujoco: timestep must be positive")
    if np.any(plant.coulomb != 0) or plant.static_friction is not None:
        raise ValueError(
            "build_mujoco: the MuJoCo scene models no Coulomb or static (stick-slip) joint friction; "
            "build the plant without it (truth.coulomb_friction = truth.static_friction = 0)"
        )
    if np.any(plant.viscous != 0) and not viscous_friction:
        raise ValueError(
            "build_mujoco: the plant has viscous joint friction; pass viscous_friction=True to model it as "
            "MuJoCo joint damping, or build the plant without it"
        )


def _new_spec(gravity: np.ndarray, timestep: float) -> mujoco.MjSpec:
    """An empty spec with the scene's compiler flags and options (gravity m/s^2, world axes;
    time step s): RK4, dense Newton solver, contacts off."""
    spec = mujoco.MjSpec()
    spec.modelname = "coopmanip_plant"
    # Inertias come only from the explicit values below, never from (visual) geoms.
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    # Keep the object's body frame at O (alignment would move it to the COM and
    # change the meaning of the free joint's qpos/qvel).
    spec.compiler.alignfree = False
    opt = spec.option
    opt.timestep = float(timestep)
    opt.gravity = np.array(gravity, dtype=float)
    opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    opt.solver = mujoco.mjtSolver.mjSOL_NEWTON
    # Equality-only problems are quadratic: Newton converges in one step; the
    # tight tolerance only guards against early termination.
    opt.tolerance = 1e-12
    opt.iterations = 50
    opt.jacobian = mujoco.mjtJacobian.mjJAC_DENSE
    opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    return spec


def _add_object_joint(body, jm, X: pin.SE3, parent: int, name: str) -> None:
    """The object's free joint on its body (the object must hang from the universe at identity)."""
    if jm.shortname() != "JointModelFreeFlyer" or parent != 0 or not X.isIdentity():
        raise ValueError("build_mujoco: the object must be a free-flyer child of the universe at identity")
    fj = body.add_freejoint(name=name)
    fj.align = mujoco.mjtAlignFree.mjALIGNFREE_FALSE


def _add_hinge(body, jm, plant: PlantModel, name: str) -> None:
    """An arm's revolute joint as a MuJoCo hinge with its rotor armature (kg m^2) and viscous
    friction as damping (N m s/rad); no limits, no dry friction."""
    if jm.nq != 1 or jm.nv != 1:
        raise ValueError(f"build_mujoco: joint {name} ({jm.shortname()}) is not a 1-dof revolute joint")
    body.add_joint(
        name=name,
        type=mujoco.mjtJoint.mjJNT_HINGE,
        axis=_hinge_axis(jm),
        pos=np.zeros(3),  # Pinocchio's joint frame is the body frame
        armature=float(plant.model.armature[jm.idx_v]),
        # plant.viscous is indexed like the plant's arm velocities (zero unless allowed above).
        damping=float(plant.viscous[jm.idx_v]),
        frictionloss=0.0,
        limited=mujoco.mjtLimited.mjLIMITED_FALSE,
    )


def _add_bodies(spec: mujoco.MjSpec, plant: PlantModel) -> dict:
    """One MuJoCo body per Pinocchio joint, placed like the joint in its parent joint's frame,
    with that joint's inertia and hinge (the object's: its free joint). Returns Pinocchio joint
    id -> MuJoCo body (``0``: the world body)."""
    m = plant.model
    bodies = {0: spec.worldbody}
    for j in range(1, m.njoints):
        parent = int(m.parents[j])
        X = m.jointPlacements[j]
        name = m.names[j]
        b = bodies[parent].add_body(name=name, pos=np.array(X.translation, dtype=float), quat=_quat_wxyz(X.rotation))
        _set_inertia(b, m.inertias[j])
        if j == plant.object_joint:
            _add_object_joint(b, m.joints[j], X, parent, name)
        else:
            _add_hinge(b, m.joints[j], plant, name)
        bodies[j] = b
    return bodies


def _add_grasp_welds(spec: mujoco.MjSpec, plant: PlantModel, bodies: dict, timestep: float) -> None:
    """One weld per grasp, ``grasp<i>``, between the sites ``grasp<i>_ee`` and ``grasp<i>_obj``
    placed like the constraint's two joint placements."""
    # Site-based welds align the two site frames whatever the default configuration
    # (eq_data is then unused except for torquescale): the weld holds oMi[joint1] *
    # joint1_placement == oMi[joint2] * joint2_placement, exactly the Pinocchio constraint.
    solref = weld_solref(timestep)
    for i, cm in enumerate(plant.constraints):
        X1, X2 = cm.joint1_placement, cm.joint2_placement
        s1 = bodies[int(cm.joint1_id)].add_site(
            name=f"grasp{i}_ee", pos=np.array(X1.translation, dtype=float), quat=_quat_wxyz(X1.rotation)
        )
        s2 = bodies[int(cm.joint2_id)].add_site(
            name=f"grasp{i}_obj", pos=np.array(X2.translation, dtype=float), quat=_quat_wxyz(X2.rotation)
        )
        e = spec.add_equality(
            name=f"grasp{i}",
            type=mujoco.mjtEq.mjEQ_WELD,
            objtype=mujoco.mjtObj.mjOBJ_SITE,
            name1=s1.name,
            name2=s2.name,
        )
        data = np.zeros(mujoco.mjNEQDATA)
        data[10] = 1.0  # torquescale (m): rotational residual weighted like 1 m of lever
        e.data = data
        e.solref = np.array(solref)
        e.solimp = np.array(WELD_SOLIMP)


def _compiled_scene(model: mujoco.MjModel, spec: mujoco.MjSpec, plant: PlantModel, visual: bool) -> MujocoScene:
    """The compiled model with the maps between the plant's and MuJoCo's state layouts (by the
    joints' and welds' names)."""
    m = plant.model
    plant_q, plant_v, mj_q, mj_v = [], [], [], []
    body_of_joint = np.zeros(m.njoints, dtype=int)
    for j in range(1, m.njoints):
        name = m.names[j]
        body_of_joint[j] = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
        if j == plant.object_joint:
            continue
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        plant_q.append(m.joints[j].idx_q)
        plant_v.append(m.joints[j].idx_v)
        mj_q.append(model.jnt_qposadr[jid])
        mj_v.append(model.jnt_dofadr[jid])
    ojid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, m.names[plant.object_joint])
    welds = np.array(
        [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_EQUALITY, f"grasp{i}") for i in range(len(plant.constraints))],
        dtype=int,
    )
    if model.nv != m.nv or model.nq != m.nq:
        raise RuntimeError(
            f"build_mujoco: dimension mismatch (MuJoCo nq={model.nq} nv={model.nv}, plant {m.nq}/{m.nv})"
        )
    return MujocoScene(
        model=model,
        plant_q=np.array(plant_q, dtype=int),
        plant_v=np.array(plant_v, dtype=int),
        mj_q=np.array(mj_q, dtype=int),
        mj_v=np.array(mj_v, dtype=int),
        obj_qpos=int(model.jnt_qposadr[ojid]),
        obj_dof=int(model.jnt_dofadr[ojid]),
        obj_body=int(body_of_joint[plant.object_joint]),
        object_q=plant.object_q,
        object_v=plant.object_v,
        body_of_joint=body_of_joint,
        welds=welds,
        plant_nq=m.nq,
        plant_nv=m.nv,
        spec=spec,
        object_geom=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "object_visual") if visual else -1,
    )


def build_mujoco(
    plant: PlantModel, timestep: float = 1e-3, viscous_friction: bool = False, visual: bool = False
) -> MujocoScene:
    """Build the MuJoCo model of ``plant`` (time step in s).

    No collision geometry, no joint limits: the scene holds exactly what the
    Pinocchio plant's dynamics hold (rigid bodies, rotor armature, gravity,
    grasp welds). ``visual``: also the arms' URDF visual shapes and the object
    as a box of its size (:func:`_add_visuals`), for rendering and export only:
    non-colliding and without mass (inertias stay the explicit ones), so the
    dynamics are those of the scene without them. Joint friction (:class:`~coopmanip.sim.plant.ArmTruth`):
    viscous friction becomes MuJoCo joint damping when ``viscous_friction``
    is true and is refused otherwise; Coulomb and static (stick-slip) friction
    are always refused (no MuJoCo counterpart), rather than silently simulated
    without them.
    """
    _check_supported(plant, timestep, viscous_friction)
    spec = _new_spec(plant.model.gravity.linear, timestep)
    bodies = _add_bodies(spec, plant)
    _add_grasp_welds(spec, plant, bodies, timestep)
    if visual:
        _add_visuals(spec, plant, bodies)
    return _compiled_scene(spec.compile(), spec, plant, visual)


#: MuJoCo geom group of the visual shapes (MuJoCo Menagerie's habit: 2 visual, 3 collision).
VISUAL_GROUP = 2
#: Colour of the object's box (r, g, b, a).
OBJECT_RGBA = (0.2, 0.45, 0.85, 1.0)

_PRIMITIVES = {
    "box": mujoco.mjtGeom.mjGEOM_BOX,
    "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
    "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE,
    "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
}


def _visual_geom(body, name: str, X: pin.SE3, rgba, **kw):
    # contype = conaffinity = 0: never in a contact pair (contacts are also disabled
    # scene-wide); mass 0 keeps the geom out of any inertia sum, although the compiler
    # takes inertias from the explicit values only (inertiafromgeom false).
    return body.add_geom(
        name=name,
        pos=np.array(X.translation, dtype=float),
        quat=_quat_wxyz(X.rotation),
        rgba=np.asarray(rgba, dtype=float),
        contype=0,
        conaffinity=0,
        group=VISUAL_GROUP,
        mass=0.0,
        **kw,
    )


def _add_visuals(spec: mujoco.MjSpec, plant: PlantModel, bodies: dict) -> None:
    """The arms' visual shapes (:func:`~coopmanip.models.visual.arm_visuals`) on the bodies of
    their joints, meshes as MuJoCo mesh assets (one per distinct mesh, shared by arms
    of the same robot), and the object's box (edge lengths ``plant.obj.size``) centred on ``O``;
    a sky texture and one light (neither touches the dynamics)."""
    from ..models.visual import arm_visuals

    meshes: dict[int, str] = {}
    for i, arm in enumerate(plant.arms):
        for k, sh in enumerate(arm_visuals(arm)):
            body = spec.worldbody if sh.joint == "" else bodies[plant.model.getJointId(f"a{i}/{sh.joint}")]
            name = f"a{i}/visual{k}_{sh.name}"
            if sh.kind == "mesh":
                assert sh.vertices is not None and sh.faces is not None
                key = id(sh.vertices)
                if key not in meshes:
                    meshes[key] = f"mesh{len(meshes)}_{sh.name}"
                    mesh = spec.add_mesh(name=meshes[key])
                    mesh.uservert = sh.vertices.ravel()
                    mesh.userface = sh.faces.ravel()
                    # a surface, not a solid: URDF meshes need not be closed (no volume check)
                    mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
                _visual_geom(body, name, sh.placement, sh.rgba, type=mujoco.mjtGeom.mjGEOM_MESH, meshname=meshes[key])
            else:
                size = np.zeros(3)
                size[: len(sh.size)] = sh.size
                _visual_geom(body, name, sh.placement, sh.rgba, type=_PRIMITIVES[sh.kind], size=size)
    # For the eye only (MuJoCo's viewer, the renderer): a gradient sky and a light from above.
    spec.add_texture(
        name="sky",
        type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
        rgb1=np.array([0.75, 0.8, 0.88]),
        rgb2=np.array([0.25, 0.28, 0.33]),
        width=256,
        height=256,
    )
    spec.worldbody.add_light(name="top", pos=np.array([0.0, 0.0, 3.0]), dir=np.array([0.0, 0.0, -1.0]))
    # An object of unknown shape (no size) shows as a 2 cm sphere at O.
    kind, half = (
        (mujoco.mjtGeom.mjGEOM_BOX, 0.5 * np.asarray(plant.obj.size, dtype=float))
        if plant.obj.size is not None
        else (mujoco.mjtGeom.mjGEOM_SPHERE, np.array([0.02, 0.0, 0.0]))
    )
    _visual_geom(bodies[plant.object_joint], "object_visual", pin.SE3.Identity(), OBJECT_RGBA, type=kind, size=half)


# --- state conversion -------------------------------------------------------------


def _object_rotation(q_obj: np.ndarray) -> np.ndarray:
    return matrix_from_quat(quat_wxyz_from_xyzw(q_obj[3:7]))


def set_state(scene: MujocoScene, data: mujoco.MjData, q: np.ndarray, v: np.ndarray) -> None:
    """Write plant ``(q, v)`` into ``data.qpos`` / ``data.qvel`` (no ``mj_forward``).

    Object: ``qpos = [p_WO; quat w,x,y,z]``; ``qvel = [R nu_lin (world); nu_ang (body)]``
    for the plant body twist ``nu = [R^T pdot; R^T omega]``.
    """
    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    data.qpos[scene.mj_q] = q[scene.plant_q]
    data.qvel[scene.mj_v] = v[scene.plant_v]
    qo = q[scene.object_q]
    nu = v[scene.object_v]
    R = _object_rotation(qo)
    oq, ov = scene.obj_qpos, scene.obj_dof
    data.qpos[oq : oq + 3] = qo[:3]
    data.qpos[oq + 3 : oq + 7] = quat_to_mujoco(quat_wxyz_from_xyzw(qo[3:7]))
    data.qvel[ov : ov + 3] = R @ nu[:3]
    data.qvel[ov + 3 : ov + 6] = nu[3:]


def get_state(scene: MujocoScene, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
    """Plant ``(q, v)`` from ``data.qpos`` / ``data.qvel`` (inverse of :func:`set_state`)."""
    q = np.zeros(scene.plant_nq)
    v = np.zeros(scene.plant_nv)
    q[scene.plant_q] = data.qpos[scene.mj_q]
    v[scene.plant_v] = data.qvel[scene.mj_v]
    oq, ov = scene.obj_qpos, scene.obj_dof
    z = quat_from_mujoco(data.qpos[oq + 3 : oq + 7])
    z = z / np.linalg.norm(z)
    qo = np.concatenate((data.qpos[oq : oq + 3], quat_xyzw_from_wxyz(z)))
    q[scene.object_q] = qo
    R = _object_rotation(qo)
    v[scene.object_v] = np.concatenate((R.T @ data.qvel[ov : ov + 3], data.qvel[ov + 3 : ov + 6]))
    return q, v


def accelerations(
    scene: MujocoScene,
    data: mujoco.MjData,
    q: np.ndarray,
    v: np.ndarray,
    tau: np.ndarray,
    object_wrench_W: np.ndarray | None = None,
) -> np.ndarray:
    """Plant-ordered joint accelerations (rad/s^2; object: time derivative of its body twist).

    ``tau`` (plant nv, N m) goes into ``qfrc_applied`` for the arm joints; the
    object's entries are ignored and ``object_wrench_W`` (world, at ``O``; none
    = zero) acts on the free joint, as in
    :func:`~coopmanip.sim.plant.forward_dynamics` (see :func:`apply_forces`).
    Leaves ``data`` after ``mj_forward`` with that ``qfrc_applied``.

    The object block converts MuJoCo's ``[pddot (world); omegadot (body)]`` to
    the derivative of Pinocchio's body twist: ``d/dt (R^T pdot) = R^T pddot - omega_b x (R^T pdot)``.
    """
    set_state(scene, data, q, v)
    apply_forces(scene, data, q, tau, object_wrench_W)
    mujoco.mj_forward(scene.model, data)
    a = np.zeros(scene.plant_nv)
    a[scene.plant_v] = data.qacc[scene.mj_v]
    ov = scene.obj_dof
    R = _object_rotation(np.asarray(q, dtype=float)[scene.object_q])
    nu = np.asarray(v, dtype=float)[scene.object_v]
    acc = data.qacc[ov : ov + 6]
    a_lin = R.T @ acc[:3] - np.cross(nu[3:], nu[:3])
    a[scene.object_v] = np.concatenate((a_lin, acc[3:]))
    return a


# --- applied forces and grasp wrenches ---------------------------------------------


def apply_forces(
    scene: MujocoScene,
    data: mujoco.MjData,
    q: np.ndarray,
    tau: np.ndarray,
    object_wrench_W: np.ndarray | None = None,
) -> None:
    """Write plant-ordered joint torques and an object wrench into ``data.qfrc_applied``.

    ``tau`` (plant nv, N m): the arm entries go to the hinges, the object's
    entries are ignored (as in :func:`~coopmanip.sim.plant.forward_dynamics`).
    ``object_wrench_W`` (``[N; N m]``, world axes, moment about ``O``) goes to
    the free joint as ``[F; R^T n_O]`` (``R`` from the plant configuration
    ``q``). ``xfrc_applied`` is zeroed.
    """
    tau = np.asarray(tau, dtype=float)
    data.qfrc_applied[:] = 0.0
    data.xfrc_applied[:] = 0.0
    data.qfrc_applied[scene.mj_v] = tau[scene.plant_v]
    if object_wrench_W is not None:
        w = np.asarray(object_wrench_W, dtype=float)
        R = _object_rotation(np.asarray(q, dtype=float)[scene.object_q])
        ov = scene.obj_dof
        data.qfrc_applied[ov : ov + 3] = w[:3]
        data.qfrc_applied[ov + 3 : ov + 6] = R.T @ w[3:]


def grasp_wrenches(scene: MujocoScene, data: mujoco.MjData, p_EO_O) -> tuple[np.ndarray, np.ndarray]:
    """Each weld's wrench on the object, after ``mj_forward`` (or a step's first stage).

    Returns ``(wrench_O, wrench_E)``, both (N, 6) ``[force; moment]`` in world
    axes, with the plant's meaning (:class:`~coopmanip.sim.plant.PlantAcceleration`):
    ``wrench_O`` at ``O``; ``wrench_E`` the paper's ``f_i``, referred to the grasp
    point, ``n_E = n_O + (R p_EO_O) x F``. ``p_EO_O``: one grasp offset per weld
    (object axes, m). Rows of inactive welds (``data.eq_active`` 0) are zero.
    """
    m = scene.model
    if m.opt.jacobian != mujoco.mjtJacobian.mjJAC_DENSE:
        raise ValueError("grasp_wrenches: needs the dense constraint Jacobian of build_mujoco")
    N = len(scene.welds)
    wO = np.zeros((N, 6))
    wE = np.zeros((N, 6))
    nefc = int(data.nefc)
    if nefc == 0:
        return wO, wE
    ov = scene.obj_dof
    J_obj = data.efc_J[: nefc * m.nv].reshape(nefc, m.nv)[:, ov : ov + 6]
    force = data.efc_force[:nefc]
    is_eq = data.efc_type[:nefc] == mujoco.mjtConstraint.mjCNSTR_EQUALITY
    eq_id = data.efc_id[:nefc]
    R = data.xmat[scene.obj_body].reshape(3, 3)
    for i, e in enumerate(scene.welds):
        rows = is_eq & (eq_id == e)
        if not np.any(rows):
            continue
        g = J_obj[rows].T @ force[rows]  # free-joint generalized force: [F world; n_O body axes]
        F, n_O = g[:3], R @ g[3:]
        wO[i, :3], wO[i, 3:] = F, n_O
        wE[i, :3] = F
        wE[i, 3:] = n_O + cross(R @ np.asarray(p_EO_O[i], dtype=float), F)
    return wO, wE
