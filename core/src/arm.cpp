// Mirror of coopmanip/models/arm.py and models/task.py (see include/coopmanip/arm.hpp).
//
// Each Pinocchio call goes to an instantiation exported by the `pin` wheel's
// libpinocchio_default.so (src/pinocchio_algorithms.hpp): the same code the Python
// bindings run.
#include "coopmanip/arm.hpp"

#include <algorithm>
#include <cstdio>
#include <limits>

#include "pinocchio_algorithms.hpp"

namespace coopmanip
{
  namespace
  {
    constexpr pinocchio::ReferenceFrame LWA = pinocchio::LOCAL_WORLD_ALIGNED;
    typedef Eigen::Ref<const VectorXd> RefC;

    template<typename... Args>
    std::string format(const char * fmt, Args... args)
    {
      char buf[512];
      std::snprintf(buf, sizeof(buf), fmt, args...);
      return std::string(buf);
    }

    void checkSize(Eigen::Index got, int want, const char * what)
    {
      if (got != want)
        throw std::invalid_argument(format("%s has size %ld, expected %d", what, long(got), want));
    }

    /// 1-norm (largest column sum of absolute values), numpy's norm(A, 1). A plain loop:
    /// Eigen's colwise().sum() would evaluate into a heap temporary.
    double norm1(const MatrixXd & A)
    {
      double best = 0.0;
      for (Eigen::Index j = 0; j < A.cols(); ++j)
        best = std::max(best, A.col(j).cwiseAbs().sum());
      return best;
    }

  } // namespace

  void squareInverse(const ArmModel & arm, Eigen::PartialPivLU<MatrixXd> & lu, const MatrixXd & J, MatrixXd & J_inv)
  {
    if (J.rows() != J.cols())
      throw SingularConfigurationError(format(
        "%s: task-space terms need as many joints (%d) as task coordinates (%d); use the "
        "joint-space terms and nullspace_projector for redundant arms",
        arm.name.c_str(), arm.nv(), arm.task.dim()));
    lu.compute(J);
    // LAPACK's getrf (numpy.linalg.inv) reports an exactly zero pivot as singular.
    const bool singular = (lu.matrixLU().diagonal().array() == 0.0).any();
    double cond = std::numeric_limits<double>::infinity();
    if (!singular)
    {
      // J^-1 = U^-1 L^-1 P, solved in place (lu.inverse() would allocate a temporary).
      J_inv.setZero();
      const auto & perm = lu.permutationP().indices();
      for (Eigen::Index i = 0; i < J_inv.cols(); ++i)
        J_inv(perm[i], i) = 1.0;
      lu.matrixLU().template triangularView<Eigen::UnitLower>().solveInPlace(J_inv);
      lu.matrixLU().template triangularView<Eigen::Upper>().solveInPlace(J_inv);
      // 1-norm condition number: as telling as the 2-norm one near a singularity.
      cond = norm1(J) * norm1(J_inv);
    }
    if (!(cond < arm.max_condition))
      throw SingularConfigurationError(format(
        "%s: task Jacobian condition number %.3g exceeds %.3g (kinematic singularity); move "
        "the arm base or the grasp away from it",
        arm.name.c_str(), cond, arm.max_condition));
  }


  TaskSpace::TaskSpace(std::string name_, std::vector<int> rows_)
  : name(std::move(name_))
  , rows(std::move(rows_))
  {
    for (int r : rows)
      if (r < 0 || r > 5)
        throw std::invalid_argument("TaskSpace: rows must be indices into 0..5");
  }

  TaskSpace spatialTask()
  {
    return TaskSpace("spatial", {0, 1, 2, 3, 4, 5});
  }

  TaskSpace planarXZPitchTask()
  {
    return TaskSpace("planar_xz_pitch", {0, 2, 4});
  }

  ArmModel::ArmModel(
    std::string name_,
    const pinocchio::Model & model_,
    pinocchio::FrameIndex ee_frame_id_,
    TaskSpace task_,
    double max_condition_)
  : name(std::move(name_))
  , model(model_)
  , ee_frame_id(ee_frame_id_)
  , task(std::move(task_))
  , max_condition(max_condition_)
  {
    if (ee_frame_id >= static_cast<pinocchio::FrameIndex>(model.nframes))
      throw std::invalid_argument(format(
        "%s: ee_frame_id %lu is not a frame of the model (%d frames)", name.c_str(),
        static_cast<unsigned long>(ee_frame_id), model.nframes));
    if (task.dim() == 0)
      throw std::invalid_argument(name + ": empty task space");
  }

  ArmData ArmModel::createData() const
  {
    return ArmData(*this);
  }

  ArmData::ArmData(const ArmModel & arm)
  : pin_data(arm.model)
  , X_WE(SE3::Identity())
  , J_WE_W(Matrix6Xd::Zero(6, arm.nv()))
  , dJ_WE_W(Matrix6Xd::Zero(6, arm.nv()))
  , v_WE_W(Vector6d::Zero())
  , M(MatrixXd::Zero(arm.nv(), arm.nv()))
  , C(MatrixXd::Zero(arm.nv(), arm.nv()))
  , g(VectorXd::Zero(arm.nv()))
  , Y(MatrixXd::Zero(arm.nv(), arm.nparams()))
  , J(MatrixXd::Zero(arm.task.dim(), arm.nv()))
  , Y_task(MatrixXd::Zero(arm.task.dim(), arm.nparams()))
  , zero(VectorXd::Zero(arm.nv()))
  , v_plus(VectorXd::Zero(arm.nv()))
  , v_minus(VectorXd::Zero(arm.nv()))
  , qd_r(VectorXd::Zero(arm.nv()))
  , qdd_r(VectorXd::Zero(arm.nv()))
  , tmp_k(VectorXd::Zero(arm.task.dim()))
  , Y_a(MatrixXd::Zero(arm.nv(), 10 * (arm.model.njoints - 1)))
  , Y_p(MatrixXd::Zero(arm.nv(), 10 * (arm.model.njoints - 1)))
  , tmp_kn(MatrixXd::Zero(arm.task.dim(), arm.nv()))
  , tmp_nk(MatrixXd::Zero(arm.nv(), arm.task.dim()))
  , tmp_nn(MatrixXd::Zero(arm.nv(), arm.nv()))
  , lu(arm.task.dim())
  {
    const int k = arm.task.dim(), n = arm.nv();
    td.J = MatrixXd::Zero(k, n);
    td.Jdot = MatrixXd::Zero(k, n);
    td.J_inv = MatrixXd::Zero(n, k);
    td.M = MatrixXd::Zero(k, k);
    td.C = MatrixXd::Zero(k, k);
    td.g = VectorXd::Zero(k);
    tmp_kk = MatrixXd::Zero(k, k);
    tmp_k2 = VectorXd::Zero(k);
  }

  // --- kinematics ---------------------------------------------------------------

  const SE3 & eePlacement(const ArmModel & arm, ArmData & data, const VectorXd & q)
  {
    checkSize(q.size(), arm.nq(), "q");
    pinocchio::framesForwardKinematics(arm.model, data.pin_data, q);
    data.X_WE = data.pin_data.oMf[arm.ee_frame_id];
    return data.X_WE;
  }

  const Matrix6Xd & eeJacobian(const ArmModel & arm, ArmData & data, const VectorXd & q)
  {
    checkSize(q.size(), arm.nq(), "q");
    // The Python binding fills a zero matrix: columns outside the support stay 0.
    data.J_WE_W.setZero();
    pinocchio::computeFrameJacobian(arm.model, data.pin_data, q, arm.ee_frame_id, LWA, data.J_WE_W);
    return data.J_WE_W;
  }

  const Matrix6Xd &
  eeJacobianDot(const ArmModel & arm, ArmData & data, const VectorXd & q, const VectorXd & v)
  {
    checkSize(q.size(), arm.nq(), "q");
    checkSize(v.size(), arm.nv(), "v");
    pinocchio::Data & d = data.pin_data;
    pinocchio::impl::computeJointJacobiansTimeVariation(arm.model, d, RefC(q), RefC(v));
    pinocchio::updateFramePlacements(arm.model, d);
    data.dJ_WE_W.setZero();
    pinocchio::getFrameJacobianTimeVariation(arm.model, d, arm.ee_frame_id, LWA, data.dJ_WE_W);
    return data.dJ_WE_W;
  }

  const Vector6d &
  eeTwist(const ArmModel & arm, ArmData & data, const VectorXd & q, const VectorXd & v)
  {
    checkSize(v.size(), arm.nv(), "v");
    data.v_WE_W.noalias() = eeJacobian(arm, data, q) * v;
    return data.v_WE_W;
  }

  // --- joint-space dynamics -------------------------------------------------------

  const MatrixXd & massMatrix(const ArmModel & arm, ArmData & data, const VectorXd & q)
  {
    checkSize(q.size(), arm.nq(), "q");
    // The wheel instantiates crba for Eigen::Ref<const VectorXd> (Python's default convention).
    const MatrixXd & Mu =
      pinocchio::crba(arm.model, data.pin_data, RefC(q), pinocchio::Convention::LOCAL);
    // np.triu(M) + np.triu(M, 1).T: the upper triangle, mirrored.
    data.M.triangularView<Eigen::Upper>() = Mu.triangularView<Eigen::Upper>();
    data.M.triangularView<Eigen::StrictlyLower>() = Mu.transpose();
    return data.M;
  }

  const MatrixXd &
  coriolisMatrix(const ArmModel & arm, ArmData & data, const VectorXd & q, const VectorXd & v)
  {
    checkSize(q.size(), arm.nq(), "q");
    checkSize(v.size(), arm.nv(), "v");
    data.C = pinocchio::impl::computeCoriolisMatrix(arm.model, data.pin_data, RefC(q), RefC(v));
    return data.C;
  }

  const VectorXd & gravityTorque(const ArmModel & arm, ArmData & data, const VectorXd & q)
  {
    checkSize(q.size(), arm.nq(), "q");
    data.g = pinocchio::impl::computeGeneralizedGravity(arm.model, data.pin_data, RefC(q));
    return data.g;
  }

  VectorXd inertialParameters(const ArmModel & arm)
  {
    const pinocchio::Model & m = arm.model;
    VectorXd theta(arm.nparams());
    for (int j = 1; j < m.njoints; ++j)
      theta.segment<10>(10 * (j - 1)) = m.inertias[static_cast<std::size_t>(j)].toDynamicParameters();
    theta.tail(m.nv) = m.armature;
    return theta;
  }

  const MatrixXd & jointRegressor(
    const ArmModel & arm,
    ArmData & data,
    const VectorXd & q,
    const VectorXd & v,
    const VectorXd & v_r,
    const VectorXd & a_r)
  {
    checkSize(q.size(), arm.nq(), "q");
    checkSize(v.size(), arm.nv(), "v");
    checkSize(v_r.size(), arm.nv(), "v_r");
    checkSize(a_r.size(), arm.nv(), "a_r");
    const pinocchio::Model & m = arm.model;
    pinocchio::Data & d = data.pin_data;
    const int nb = 10 * (m.njoints - 1);
    // Y theta = M a_r + C(q, v) v_r + g with the Christoffel term by polarization:
    // C(q, v) v_r = 1/4 [c(v + v_r) - c(v - v_r)] (gravity cancels in the difference).
    data.Y_a = pinocchio::computeJointTorqueRegressor(m, d, q, data.zero, a_r);
    data.v_plus = v + v_r;
    data.v_minus = v - v_r;
    data.Y_p = pinocchio::computeJointTorqueRegressor(m, d, q, data.v_plus, data.zero);
    const MatrixXd & Y_m = pinocchio::computeJointTorqueRegressor(m, d, q, data.v_minus, data.zero);
    data.Y.leftCols(nb) = data.Y_a + 0.25 * (data.Y_p - Y_m);
    // Armature columns diag(a_r), which Pinocchio's regressor leaves out.
    data.Y.rightCols(m.nv) = a_r.asDiagonal();
    return data.Y;
  }

  // --- task space -----------------------------------------------------------------

  const MatrixXd & taskJacobian(const ArmModel & arm, ArmData & data, const VectorXd & q)
  {
    arm.task.rowsOf(eeJacobian(arm, data, q), data.J);
    return data.J;
  }

  const TaskDynamics &
  taskDynamics(const ArmModel & arm, ArmData & data, const VectorXd & q, const VectorXd & v)
  {
    TaskDynamics & td = data.td;
    td.J = taskJacobian(arm, data, q);
    squareInverse(arm, data.lu, td.J, data.td.J_inv);
    arm.task.rowsOf(eeJacobianDot(arm, data, q, v), td.Jdot);
    const MatrixXd & Mq = massMatrix(arm, data, q);
    const MatrixXd & Cq = coriolisMatrix(arm, data, q, v);
    const VectorXd & gq = gravityTorque(arm, data, q);
    const MatrixXd & Ji = td.J_inv;
    // M = Ji^T Mq Ji, evaluated left to right as numpy does.
    data.tmp_kn.noalias() = Ji.transpose() * Mq;
    data.tmp_kk.noalias() = data.tmp_kn * Ji;
    td.M = 0.5 * (data.tmp_kk + data.tmp_kk.transpose());
    // C = Ji^T (Cq - Mq Ji Jd) Ji.
    data.tmp_nk.noalias() = Mq * Ji;
    data.tmp_nn.noalias() = data.tmp_nk * td.Jdot;
    data.tmp_nn = Cq - data.tmp_nn;
    data.tmp_kn.noalias() = Ji.transpose() * data.tmp_nn;
    td.C.noalias() = data.tmp_kn * Ji;
    td.g.noalias() = Ji.transpose() * gq;
    return td;
  }

  const MatrixXd & taskRegressor(
    const ArmModel & arm,
    ArmData & data,
    const VectorXd & q,
    const VectorXd & v,
    const VectorXd & v_r,
    const VectorXd & a_r)
  {
    checkSize(v_r.size(), arm.task.dim(), "v_r");
    checkSize(a_r.size(), arm.task.dim(), "a_r");
    TaskDynamics & td = data.td;
    td.J = taskJacobian(arm, data, q);
    squareInverse(arm, data.lu, td.J, data.td.J_inv);
    arm.task.rowsOf(eeJacobianDot(arm, data, q, v), td.Jdot);
    const MatrixXd & Ji = td.J_inv;
    // qdot_r = J^-1 v_r, qddot_r = J^-1 (a_r - Jdot qdot_r).
    data.qd_r.noalias() = Ji * v_r;
    data.tmp_k2.noalias() = td.Jdot * data.qd_r;
    data.tmp_k = a_r - data.tmp_k2;
    data.qdd_r.noalias() = Ji * data.tmp_k;
    const MatrixXd & Y = jointRegressor(arm, data, q, v, data.qd_r, data.qdd_r);
    data.Y_task.noalias() = Ji.transpose() * Y;
    return data.Y_task;
  }

} // namespace coopmanip
