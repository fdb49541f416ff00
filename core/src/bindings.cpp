// Thin nanobind bindings of the C++ core (module coopmanip_core._core). Python names
// and argument orders are those of the Python reference (coopmanip.models.arm,
// coopmanip.sim.plant, coopmanip.sim.integrate); results are returned as new numpy
// arrays (copies of the references the C++ functions return).
#include <optional>

#include <nanobind/nanobind.h>
#include <nanobind/eigen/dense.h>
#include <nanobind/stl/optional.h>
#include <nanobind/stl/pair.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include "coopmanip/arm.hpp"
#include "coopmanip/disturbances.hpp"
#include "coopmanip/integrate.hpp"
#include "coopmanip/plant.hpp"
#include "coopmanip/serialization.hpp"

namespace nb = nanobind;
using namespace nb::literals;
using namespace coopmanip;

namespace
{
  // Python exception types for the C++ errors; set by coopmanip_core/__init__.py
  // (coopmanip's own SingularConfigurationError when coopmanip is importable).
  PyObject * g_singular_error = nullptr;
  PyObject * g_linalg_error = nullptr;

  SE3 se3FromHomogeneous(const Eigen::Matrix4d & H)
  {
    return SE3(Matrix3d(H.topLeftCorner<3, 3>()), Vector3d(H.topRightCorner<3, 1>()));
  }

  ObjectNorm objectNormFromString(const std::string & s)
  {
    if (s == "pose")
      return ObjectNorm::Pose;
    if (s == "pose_rate")
      return ObjectNorm::PoseRate;
    throw std::invalid_argument("object_norm must be 'pose' or 'pose_rate', got '" + s + "'");
  }

  struct StepResult
  {
    VectorXd q, v;
    PlantAcceleration acc;
  };

  /// The C++ errors as Python exceptions (the host library may set its own types).
  void bindErrors(nb::module_ & m)
  {
    m.doc() = "coopmanip C++ core (per-arm task-space terms, constrained plant) on Pinocchio";

    nb::register_exception_translator([](const std::exception_ptr & p, void *) {
      try
      {
        std::rethrow_exception(p);
      }
      catch (const SingularConfigurationError & e)
      {
        PyErr_SetString(g_singular_error ? g_singular_error : PyExc_ValueError, e.what());
      }
      catch (const NonFiniteStateError & e)
      {
        PyErr_SetString(PyExc_FloatingPointError, e.what());
      }
      catch (const LinAlgError & e)
      {
        PyErr_SetString(g_linalg_error ? g_linalg_error : PyExc_RuntimeError, e.what());
      }
    });
    m.def(
      "_register_exceptions",
      [](nb::handle singular, nb::handle linalg) {
        // Kept for the life of the process (no teardown-order questions).
        Py_XINCREF(singular.ptr());
        Py_XINCREF(linalg.ptr());
        g_singular_error = singular.ptr();
        g_linalg_error = linalg.ptr();
      },
      "singular"_a, "linalg"_a);
  }

  /// ArmModel, ArmData, TaskDynamics.
  void bindArm(nb::module_ & m)
  {
    // --- arm ------------------------------------------------------------------------

    nb::class_<ArmModel>(m, "ArmModel", "An arm placed in the world (C++ mirror of coopmanip ArmModel).")
      .def(
        "__init__",
        [](ArmModel * self, const std::string & model_string, std::size_t ee_frame_id,
           std::vector<int> rows, const std::string & task_name, double max_condition,
           const std::string & name) {
          new (self) ArmModel(
            name, modelFromString(model_string), ee_frame_id, TaskSpace(task_name, std::move(rows)),
            max_condition);
        },
        "model_string"_a, "ee_frame_id"_a, "rows"_a, "task_name"_a = "", "max_condition"_a = 1e4,
        "name"_a = "",
        "From pinocchio.Model.saveToString(), the end-effector frame id and the task rows.")
      .def_ro("name", &ArmModel::name)
      .def_ro("ee_frame_id", &ArmModel::ee_frame_id)
      .def_ro("max_condition", &ArmModel::max_condition)
      .def_prop_ro("rows", [](const ArmModel & a) { return a.task.rows; })
      .def_prop_ro("task_name", [](const ArmModel & a) { return a.task.name; })
      .def_prop_ro("nq", &ArmModel::nq)
      .def_prop_ro("nv", &ArmModel::nv)
      .def_prop_ro("nparams", &ArmModel::nparams)
      .def_prop_ro("is_redundant", &ArmModel::isRedundant)
      .def(
        "create_data", [](const ArmModel & a) { return new ArmData(a); }, nb::rv_policy::take_ownership);

    nb::class_<ArmData>(m, "ArmData", "Scratch space for one arm.").def(nb::init<const ArmModel &>());

    nb::class_<TaskDynamics>(m, "TaskDynamics")
      .def_ro("J", &TaskDynamics::J)
      .def_ro("Jdot", &TaskDynamics::Jdot)
      .def_ro("J_inv", &TaskDynamics::J_inv)
      .def_ro("M", &TaskDynamics::M)
      .def_ro("C", &TaskDynamics::C)
      .def_ro("g", &TaskDynamics::g);
  }

  /// The per-arm terms (models/arm.py, models/task.py names).
  void bindArmFunctions(nb::module_ & m)
  {
    m.def(
      "ee_placement",
      [](const ArmModel & a, ArmData & d, const VectorXd & q) {
        return Eigen::Matrix4d(eePlacement(a, d, q).toHomogeneousMatrix());
      },
      "arm"_a, "data"_a, "q"_a, "X_WE as a 4x4 homogeneous matrix.");
    m.def(
      "ee_jacobian",
      [](const ArmModel & a, ArmData & d, const VectorXd & q) { return Matrix6Xd(eeJacobian(a, d, q)); },
      "arm"_a, "data"_a, "q"_a);
    m.def(
      "ee_jacobian_dot",
      [](const ArmModel & a, ArmData & d, const VectorXd & q, const VectorXd & v) {
        return Matrix6Xd(eeJacobianDot(a, d, q, v));
      },
      "arm"_a, "data"_a, "q"_a, "v"_a);
    m.def(
      "ee_twist",
      [](const ArmModel & a, ArmData & d, const VectorXd & q, const VectorXd & v) {
        return Vector6d(eeTwist(a, d, q, v));
      },
      "arm"_a, "data"_a, "q"_a, "v"_a);
    m.def(
      "mass_matrix",
      [](const ArmModel & a, ArmData & d, const VectorXd & q) { return MatrixXd(massMatrix(a, d, q)); },
      "arm"_a, "data"_a, "q"_a);
    m.def(
      "coriolis_matrix",
      [](const ArmModel & a, ArmData & d, const VectorXd & q, const VectorXd & v) {
        return MatrixXd(coriolisMatrix(a, d, q, v));
      },
      "arm"_a, "data"_a, "q"_a, "v"_a);
    m.def(
      "gravity_torque",
      [](const ArmModel & a, ArmData & d, const VectorXd & q) { return VectorXd(gravityTorque(a, d, q)); },
      "arm"_a, "data"_a, "q"_a);
    m.def("inertial_parameters", &inertialParameters, "arm"_a);
    m.def(
      "joint_regressor",
      [](const ArmModel & a, ArmData & d, const VectorXd & q, const VectorXd & v, const VectorXd & v_r,
         const VectorXd & a_r) { return MatrixXd(jointRegressor(a, d, q, v, v_r, a_r)); },
      "arm"_a, "data"_a, "q"_a, "v"_a, "v_r"_a, "a_r"_a);
    m.def(
      "task_jacobian",
      [](const ArmModel & a, ArmData & d, const VectorXd & q) { return MatrixXd(taskJacobian(a, d, q)); },
      "arm"_a, "data"_a, "q"_a);
    m.def(
      "task_dynamics",
      [](const ArmModel & a, ArmData & d, const VectorXd & q, const VectorXd & v) {
        return TaskDynamics(taskDynamics(a, d, q, v));
      },
      "arm"_a, "data"_a, "q"_a, "v"_a);
    m.def(
      "task_regressor",
      [](const ArmModel & a, ArmData & d, const VectorXd & q, const VectorXd & v, const VectorXd & v_r,
         const VectorXd & a_r) { return MatrixXd(taskRegressor(a, d, q, v, v_r, a_r)); },
      "arm"_a, "data"_a, "q"_a, "v"_a, "v_r"_a, "a_r"_a);
  }

  /// GraspConstraint and PlantModel.
  void bindGraspAndPlant(nb::module_ & m)
  {
    // --- plant ----------------------------------------------------------------------

    nb::class_<GraspConstraint>(m, "GraspConstraint", "One 6-D grasp weld (CONTACT_6D, LOCAL).")
      .def(
        "__init__",
        [](GraspConstraint * self, std::size_t joint1_id, const Eigen::Matrix4d & joint1_placement,
           std::size_t joint2_id, const Eigen::Matrix4d & joint2_placement, double Kp, double Kd,
           const std::string & name) {
          new (self) GraspConstraint{
            joint1_id, se3FromHomogeneous(joint1_placement), joint2_id,
            se3FromHomogeneous(joint2_placement), Kp, Kd, name};
        },
        "joint1_id"_a, "joint1_placement"_a, "joint2_id"_a, "joint2_placement"_a, "Kp"_a, "Kd"_a,
        "name"_a = "")
      .def_ro("joint1_id", &GraspConstraint::joint1_id)
      .def_ro("joint2_id", &GraspConstraint::joint2_id)
      .def_ro("Kp", &GraspConstraint::Kp)
      .def_ro("Kd", &GraspConstraint::Kd)
      .def_ro("name", &GraspConstraint::name);

    nb::class_<PlantModel>(m, "PlantModel", "Immutable plant description (C++ mirror of coopmanip PlantModel).")
      .def(
        "__init__",
        [](PlantModel * self, const std::string & model_string, std::vector<ArmModel> arms,
           std::vector<Vector3d> p_EO_O, std::vector<int> q_start, std::vector<int> v_start,
           std::size_t object_joint, int object_q, int object_v, std::vector<std::size_t> ee_frames,
           const std::vector<GraspConstraint> & constraints, VectorXd viscous, VectorXd coulomb,
           VectorXd coulomb_smoothing, bool blockwise) {
          new (self) PlantModel(
            modelFromString(model_string), std::move(arms), std::move(p_EO_O), std::move(q_start),
            std::move(v_start), object_joint, object_q, object_v,
            std::vector<pinocchio::FrameIndex>(ee_frames.begin(), ee_frames.end()), constraints,
            std::move(viscous), std::move(coulomb), std::move(coulomb_smoothing), blockwise);
        },
        "model_string"_a, "arms"_a, "p_EO_O"_a, "q_start"_a, "v_start"_a, "object_joint"_a,
        "object_q"_a, "object_v"_a, "ee_frames"_a, "constraints"_a, "viscous"_a, "coulomb"_a,
        "coulomb_smoothing"_a, "blockwise"_a = true)
      .def_ro("blockwise", &PlantModel::blockwise, "true when the chain is solved block-wise (else constraintDynamics)")
      .def_prop_ro("nq", [](const PlantModel & p) { return p.model.nq; })
      .def_prop_ro("nv", [](const PlantModel & p) { return p.model.nv; })
      .def_prop_ro("n_agents", &PlantModel::nAgents)
      .def_prop_ro("planar", &PlantModel::planar)
      .def_ro("arms", &PlantModel::arms)
      .def_ro("q_start", &PlantModel::q_start)
      .def_ro("v_start", &PlantModel::v_start)
      .def_ro("object_q", &PlantModel::object_q)
      .def_ro("object_v", &PlantModel::object_v)
      .def_ro("viscous", &PlantModel::viscous)
      .def_ro("coulomb", &PlantModel::coulomb)
      .def_ro("coulomb_smoothing", &PlantModel::coulomb_smoothing)
      .def(
        "create_data", [](const PlantModel & p) { return new PlantData(p); },
        nb::rv_policy::take_ownership);
  }

  /// PlantData, PlantAcceleration, StepResult.
  void bindPlantData(nb::module_ & m)
  {
    nb::class_<PlantData>(m, "PlantData", "Scratch space of the plant, with the active grasps.")
      .def(nb::init<const PlantModel &>())
      .def_prop_ro("active", [](const PlantData & d) { return std::vector<bool>(d.active); })
      .def_prop_ro(
        "prox_iter", [](const PlantData & d) { return d.prox.iter; },
        "Proximal iterations of the last constraintDynamics call.")
      .def_ro("blockwise_solves", &PlantData::blockwise_solves, "Block-wise chain solves so far.")
      .def_ro("blockwise_fallbacks", &PlantData::blockwise_fallbacks,
              "Block-wise solves that fell back to constraintDynamics (an arm's block not positive definite).");

    nb::class_<PlantAcceleration>(m, "PlantAcceleration")
      .def_ro("a", &PlantAcceleration::a)
      .def_ro("wrench_O", &PlantAcceleration::wrench_O)
      .def_ro("wrench_E", &PlantAcceleration::wrench_E);

    nb::class_<StepResult>(m, "StepResult")
      .def_ro("q", &StepResult::q)
      .def_ro("v", &StepResult::v)
      .def_ro("acc", &StepResult::acc);
  }

  /// The plant's functions (sim/plant.py names).
  void bindPlantFunctions(nb::module_ & m)
  {
    m.def(
      "set_active_grasps",
      [](const PlantModel & p, PlantData & d, const std::vector<bool> & active) { setActiveGrasps(p, d, active); },
      "plant"_a, "data"_a, "active"_a);
    m.def(
      "friction_torque",
      [](const PlantModel & p, const VectorXd & v) {
        if (v.size() != p.model.nv)
          throw std::invalid_argument("friction_torque: v must have the plant's nv entries");
        VectorXd out(p.model.nv);
        frictionTorque(p, v, out);
        return out;
      },
      "plant"_a, "v"_a);
    m.def(
      "forward_dynamics",
      [](const PlantModel & p, PlantData & d, const VectorXd & q, const VectorXd & v,
         const VectorXd & tau, std::optional<Vector6d> object_wrench_W, bool wrenches) {
        return PlantAcceleration(forwardDynamics(
          p, d, q, v, tau, object_wrench_W ? &*object_wrench_W : nullptr, wrenches));
      },
      "plant"_a, "data"_a, "q"_a, "v"_a, "tau"_a, "object_wrench_W"_a = nb::none(),
      "wrenches"_a = true);
    m.def(
      "constraint_residual",
      [](const PlantModel & p, PlantData & d, const VectorXd & q) { return constraintResidual(p, d, q); },
      "plant"_a, "data"_a, "q"_a);
    m.def(
      "project_to_constraints",
      [](const PlantModel & p, PlantData & d, VectorXd q, VectorXd v, double tol, int max_iter) {
        projectToConstraints(p, d, q, v, tol, max_iter);
        return std::make_pair(q, v);
      },
      "plant"_a, "data"_a, "q"_a, "v"_a, "tol"_a = 1e-12, "max_iter"_a = 3);
  }

  /// The paper's disturbances and the forcing of one step.
  void bindDisturbances(nb::module_ & m)
  {
    // --- disturbances, forcing, step ------------------------------------------------

    nb::class_<PaperAgentDisturbance>(m, "PaperAgentDisturbance")
      .def(
        "__init__",
        [](PaperAgentDisturbance * self, int agent, VectorXd dbar, double omega, double phase) {
          new (self) PaperAgentDisturbance{agent, std::move(dbar), omega, phase};
        },
        "agent"_a, "dbar"_a, "omega"_a, "phase"_a)
      .def_ro("agent", &PaperAgentDisturbance::agent)
      .def_ro("dbar", &PaperAgentDisturbance::dbar)
      .def_ro("omega", &PaperAgentDisturbance::omega)
      .def_ro("phase", &PaperAgentDisturbance::phase);

    nb::class_<PaperObjectDisturbance>(m, "PaperObjectDisturbance")
      .def(
        "__init__",
        [](PaperObjectDisturbance * self, VectorXd dbar, double omega, double phase,
           const std::string & object_norm) {
          new (self) PaperObjectDisturbance{std::move(dbar), omega, phase, objectNormFromString(object_norm)};
        },
        "dbar"_a, "omega"_a, "phase"_a, "object_norm"_a = "pose")
      .def_ro("dbar", &PaperObjectDisturbance::dbar)
      .def_ro("omega", &PaperObjectDisturbance::omega)
      .def_ro("phase", &PaperObjectDisturbance::phase)
      .def_prop_ro("object_norm", [](const PaperObjectDisturbance & d) {
        return std::string(d.object_norm == ObjectNorm::Pose ? "pose" : "pose_rate");
      });

    nb::class_<Forcing>(m, "Forcing", "Held arm torques (plant nv) and the paper's disturbances of one step.")
      .def(
        "__init__",
        [](Forcing * self, VectorXd tau_held, std::vector<PaperAgentDisturbance> agent_disturbances,
           std::vector<PaperObjectDisturbance> object_disturbances) {
          new (self) Forcing{std::move(tau_held), std::move(agent_disturbances), std::move(object_disturbances)};
        },
        "tau_held"_a, "agent_disturbances"_a = std::vector<PaperAgentDisturbance>(),
        "object_disturbances"_a = std::vector<PaperObjectDisturbance>())
      .def_rw("tau_held", &Forcing::tau_held)
      .def_rw("agent_disturbances", &Forcing::agent_disturbances)
      .def_rw("object_disturbances", &Forcing::object_disturbances);
  }

  /// eval_forcing, step and its n-step twin.
  void bindStep(nb::module_ & m)
  {
    m.def(
      "eval_forcing",
      [](const PlantModel & p, PlantData & d, const Forcing & f, double t, const VectorXd & q,
         const VectorXd & v) {
        checkForcing(p, f);
        VectorXd tau(p.model.nv);
        Vector6d w;
        const bool has = evalForcing(p, d, f, t, q, v, tau, w);
        return std::make_pair(tau, has ? std::optional<Vector6d>(w) : std::nullopt);
      },
      "plant"_a, "data"_a, "forcing"_a, "t"_a, "q"_a, "v"_a,
      "(tau, object wrench or None) at (t, q, v), as the Python forcing returns them.");

    m.def(
      "step",
      [](const PlantModel & p, PlantData & d, double t, const VectorXd & q, const VectorXd & v,
         double h, const Forcing & f, const std::string & scheme, bool project) {
        step(p, d, t, q, v, h, f, schemeFromString(scheme), project);
        return StepResult{d.q_next, d.v_next, d.acc};
      },
      "plant"_a, "data"_a, "t"_a, "q"_a, "v"_a, "h"_a, "forcing"_a, "scheme"_a = "rk4",
      "project"_a = true);

    m.def(
      "_step_n",
      [](const PlantModel & p, PlantData & d, double t0, VectorXd q, VectorXd v, double h,
         const Forcing & f, int n, const std::string & scheme, bool project) {
        // n steps inside C++ (t_k = t0 + k h), for timing and allocation counting.
        const Scheme s = schemeFromString(scheme);
        for (int k = 0; k < n; ++k)
        {
          step(p, d, t0 + k * h, q, v, h, f, s, project);
          q = d.q_next;
          v = d.v_next;
        }
        return std::make_pair(q, v);
      },
      "plant"_a, "data"_a, "t0"_a, "q"_a, "v"_a, "h"_a, "forcing"_a, "n"_a, "scheme"_a = "rk4",
      "project"_a = true);
  }

  /// n calls inside C++, for the allocation test and the benchmark.
  void bindDiagnostics(nb::module_ & m)
  {
    // Diagnostics for the allocation test and the benchmark: n calls inside C++.
    m.def(
      "_constraint_dynamics_n",
      [](const PlantModel & p, PlantData & d, const VectorXd & q, const VectorXd & v,
         const VectorXd & tau, int n) {
        // The plant's chain solve alone (block-wise or constraintDynamics, as the plant was
        // built), on the active grasps (no friction, no wrenches).
        for (int k = 0; k < n; ++k)
          constrainedAcceleration(p, d, q, v, tau);
      },
      "plant"_a, "data"_a, "q"_a, "v"_a, "tau"_a, "n"_a);
    m.def(
      "_arm_terms_n",
      [](const ArmModel & a, ArmData & d, const VectorXd & q, const VectorXd & v,
         const VectorXd & v_r, const VectorXd & a_r, int n) {
        // taskRegressor and taskDynamics (Y_i, M_i, C_i, g_i, J, J^-1), n times.
        for (int k = 0; k < n; ++k)
        {
          taskRegressor(a, d, q, v, v_r, a_r);
          taskDynamics(a, d, q, v);
        }
      },
      "arm"_a, "data"_a, "q"_a, "v"_a, "v_r"_a, "a_r"_a, "n"_a);
  }
} // namespace

NB_MODULE(_core, m)
{
  bindErrors(m);
  bindArm(m);
  bindArmFunctions(m);
  bindGraspAndPlant(m);
  bindPlantData(m);
  bindPlantFunctions(m);
  bindDisturbances(m);
  bindStep(m);
  bindDiagnostics(m);
}
