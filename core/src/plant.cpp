// Mirror of coopmanip/sim/plant.py (see include/coopmanip/plant.hpp).
#include "coopmanip/plant.hpp"
#include "coopmanip/blockwise.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "pinocchio_algorithms.hpp"

namespace coopmanip
{
  namespace
  {
    typedef Eigen::Ref<const VectorXd> RefC;

    void checkSize(Eigen::Index got, int want, const char * what)
    {
      if (got != want)
      {
        char buf[160];
        std::snprintf(buf, sizeof(buf), "%s has size %ld, expected %d", what, long(got), want);
        throw std::invalid_argument(buf);
      }
    }

    /// Grasp error c1Mc2 of an active constraint, as _grasp_errors computes it
    /// (data.oMi must be up to date).
    SE3 graspError(const RigidConstraintModel & cm, const pinocchio::Data & d)
    {
      return (d.oMi[cm.joint1_id] * cm.joint1_placement).actInv(d.oMi[cm.joint2_id] * cm.joint2_placement);
    }

    /// forwardKinematics, then the stacked log6 of the active grasps' errors into data.residual.
    void graspResiduals(const PlantModel & plant, PlantData & data, const VectorXd & q)
    {
      pinocchio::impl::forwardKinematics(plant.model, data.pin_data, RefC(q));
      for (std::size_t k = 0; k < data.active_models.size(); ++k)
        data.residual.segment<6>(6 * static_cast<Eigen::Index>(k)) =
          pinocchio::log6(graspError(data.active_models[k], data.pin_data)).toVector();
    }

    /// Pinocchio's constraint Jacobian of the active grasps into data.Jc (_constraint_jacobian).
    void constraintJacobian(const PlantModel & plant, PlantData & data, const VectorXd & q)
    {
      const pinocchio::Model & m = plant.model;
      pinocchio::Data & d = data.pin_data;
      pinocchio::impl::computeJointJacobians(m, d, RefC(q));
      for (std::size_t k = 0; k < data.active_models.size(); ++k)
        data.active_models[k].calc(m, d, data.active_datas[k]);
      data.Jc.setZero();  // getConstraintsJacobian only writes the constrained entries
      pinocchio::getConstraintsJacobian(m, d, data.active_models, data.active_datas, data.Jc);
    }

    /// Cholesky factor of Jc Jc^T + ridge I (_factor): the tiny ridge only matters for
    /// rank-deficient (planar) Jacobians, whose redundant rows it resolves in the
    /// least-squares sense.
    void factor(PlantData & data)
    {
      data.JJ.noalias() = data.Jc * data.Jc.transpose();
      const double n = static_cast<double>(data.JJ.rows());
      const double ridge = 1e-12 * std::max(1.0, data.JJ.trace() / n);
      data.JJ.diagonal().array() += ridge;
      data.llt.compute(data.JJ);
      if (data.llt.info() != Eigen::Success)
        throw LinAlgError("project_to_constraints: J_c J_c^T is not positive definite");
    }
  } // namespace

  PlantModel::PlantModel(
    const pinocchio::Model & model_,
    std::vector<ArmModel> arms_,
    std::vector<Vector3d> p_EO_O_,
    std::vector<int> q_start_,
    std::vector<int> v_start_,
    pinocchio::JointIndex object_joint_,
    int object_q_,
    int object_v_,
    std::vector<pinocchio::FrameIndex> ee_frames_,
    const std::vector<GraspConstraint> & constraints_,
    VectorXd viscous_,
    VectorXd coulomb_,
    VectorXd coulomb_smoothing_,
    bool blockwise_)
  : model(model_)
  , arms(std::move(arms_))
  , p_EO_O(std::move(p_EO_O_))
  , q_start(std::move(q_start_))
  , v_start(std::move(v_start_))
  , object_joint(object_joint_)
  , object_q(object_q_)
  , object_v(object_v_)
  , ee_frames(std::move(ee_frames_))
  , viscous(std::move(viscous_))
  , coulomb(std::move(coulomb_))
  , coulomb_smoothing(std::move(coulomb_smoothing_))
  {
    const std::size_t N = arms.size();
    if (N == 0)
      throw std::invalid_argument("PlantModel: no arms");
    if (p_EO_O.size() != N || q_start.size() != N || v_start.size() != N || ee_frames.size() != N
        || constraints_.size() != N)
      throw std::invalid_argument("PlantModel: one grasp offset, slice start, end-effector frame "
                                  "and grasp constraint per arm");
    if (object_joint == 0 || object_joint >= static_cast<pinocchio::JointIndex>(model.njoints))
      throw std::invalid_argument("PlantModel: object_joint is not a joint of the model");
    if (object_q + 7 > model.nq || object_v + 6 > model.nv)
      throw std::invalid_argument("PlantModel: the object's free-flyer does not fit in (nq, nv)");
    for (std::size_t i = 0; i < N; ++i)
    {
      if (q_start[i] < 0 || q_start[i] + arms[i].nq() > object_q || v_start[i] < 0
          || v_start[i] + arms[i].nv() > object_v)
        throw std::invalid_argument("PlantModel: an arm's joint slice overlaps the object's");
      if (arms[i].task.rows != arms[0].task.rows)
        throw std::invalid_argument("PlantModel: every arm must have the same task space");
    }
    checkSize(viscous.size(), object_v, "viscous");
    checkSize(coulomb.size(), object_v, "coulomb");
    checkSize(coulomb_smoothing.size(), object_v, "coulomb_smoothing");
    for (const GraspConstraint & c : constraints_)
    {
      if (c.joint1_id >= static_cast<pinocchio::JointIndex>(model.njoints)
          || c.joint2_id >= static_cast<pinocchio::JointIndex>(model.njoints))
        throw std::invalid_argument("PlantModel: a grasp constraint names a joint out of range");
      RigidConstraintModel cm(
        pinocchio::CONTACT_6D, model, c.joint1_id, c.joint1_placement, c.joint2_id,
        c.joint2_placement, pinocchio::LOCAL);
      cm.name = c.name;
      cm.setBaumgarteCorrectorParameters(
        RigidConstraintModel::BaumgarteCorrectorParameters(c.Kp, c.Kd));
      constraints.push_back(cm);
    }
    for (std::size_t i = 0; i < N; ++i)
    {
      const std::vector<pinocchio::JointIndex> & sup = model.supports[constraints[i].joint1_id];
      std::vector<int> off;
      for (pinocchio::JointIndex j = 1; j < static_cast<pinocchio::JointIndex>(model.njoints); ++j)
      {
        const int c0 = model.idx_vs[j] - v_start[i];
        if (c0 < 0 || c0 >= arms[i].nv() || std::find(sup.begin(), sup.end(), j) != sup.end())
          continue;
        for (int c = c0; c < c0 + model.nvs[j]; ++c)
          off.push_back(c);
      }
      off_support.push_back(off);
    }
    blockwise = blockwise_ && blockwiseEligible(*this);
  }

  ProximalSettings PlantModel::proximalSettings() const
  {
    // Planar arms leave the out-of-plane rows of the 6-D welds redundant: the constraint
    // Jacobian is rank-deficient and needs proximal iterations (mu > 0). Spatial chains
    // are full rank and solved exactly in one pass.
    return planar() ? ProximalSettings(1e-13, 1e-13, 1e-6, 50)
                    : ProximalSettings(1e-12, 1e-12, 0.0, 1);
  }

  PlantData PlantModel::createData() const
  {
    return PlantData(*this);
  }

  PlantData::PlantData(const PlantModel & plant)
  : pin_data(plant.model)
  , prox(plant.proximalSettings())
  {
    const int nq = plant.model.nq, nv = plant.model.nv, N = plant.nAgents();
    acc.a = VectorXd::Zero(nv);
    acc.wrench_O = WrenchStack::Zero(N, 6);
    acc.wrench_E = WrenchStack::Zero(N, 6);
    q_next = VectorXd::Zero(nq);
    v_next = VectorXd::Zero(nv);
    tau_total = VectorXd::Zero(nv);
    dq = VectorXd::Zero(nv);
    q_tmp = VectorXd::Zero(nq);
    for (VectorXd * x : {&a1, &a2, &a3, &a4, &v2, &v3, &v4, &dq_stage, &tau_stage})
      *x = VectorXd::Zero(nv);
    q_stage = VectorXd::Zero(nq);
    arm_data.reserve(static_cast<std::size_t>(N));
    for (const ArmModel & arm : plant.arms)
    {
      arm_data.emplace_back(arm);
      q_arm.push_back(VectorXd::Zero(arm.nq()));
      d_arm.push_back(VectorXd::Zero(arm.task.dim()));
      jt_arm.push_back(VectorXd::Zero(arm.nv()));
      blockwise.arms.emplace_back(arm.nv());
    }
    setActiveGrasps(plant, *this, std::vector<bool>(static_cast<std::size_t>(N), true));
  }

  void setActiveGrasps(const PlantModel & plant, PlantData & data, const std::vector<bool> & active)
  {
    if (active.size() != plant.arms.size())
      throw std::invalid_argument("set_active_grasps: one flag per agent");
    data.active = active;
    data.active_models.clear();
    data.active_datas.clear();
    for (std::size_t i = 0; i < active.size(); ++i)
      if (active[i])
      {
        data.active_models.push_back(plant.constraints[i]);
        data.active_datas.push_back(RigidConstraintData(plant.constraints[i]));
      }
    pinocchio::initConstraintDynamics(plant.model, data.pin_data, data.active_models, data.active_datas);
    const Eigen::Index m = 6 * static_cast<Eigen::Index>(data.active_models.size());
    const int nv = plant.model.nv;
    data.residual = VectorXd::Zero(m);
    data.lam = VectorXd::Zero(m);
    data.Jv = VectorXd::Zero(m);
    data.Jc = MatrixXd::Zero(m, nv);
    data.JJ = MatrixXd::Zero(m, m);
    data.llt = Eigen::LLT<MatrixXd>(m);
  }

  void frictionTorque(const PlantModel & plant, const VectorXd & v, VectorXd & out)
  {
    out.setZero();
    for (int i = 0; i < plant.object_v; ++i)
      out[i] = -plant.viscous[i] * v[i] - plant.coulomb[i] * std::tanh(v[i] / plant.coulomb_smoothing[i]);
  }

  Matrix3d objectRotation(const PlantModel & plant, const VectorXd & q)
  {
    // Pinocchio's [x, y, z, w] order, not normalized (as pin.Quaternion(vec4).matrix()).
    return Eigen::Map<const Eigen::Quaterniond>(q.data() + plant.object_q + 3).toRotationMatrix();
  }

  namespace
  {
    /// tau + friction with the object's entries replaced by its body wrench; then
    /// constraintDynamics. Returns R_WO.
    Matrix3d solve(
      const PlantModel & plant,
      PlantData & data,
      const VectorXd & q,
      const VectorXd & v,
      const VectorXd & tau,
      const Vector6d * w)
    {
      checkSize(q.size(), plant.model.nq, "q");
      checkSize(v.size(), plant.model.nv, "v");
      checkSize(tau.size(), plant.model.nv, "tau");
      VectorXd & t = data.tau_total;
      frictionTorque(plant, v, t);
      t += tau;
      const Matrix3d R = objectRotation(plant, q);
      // A free-flyer's generalized force is the body wrench at its origin in local axes.
      if (w)
      {
        t.segment<3>(plant.object_v).noalias() = R.transpose() * w->head<3>();
        t.segment<3>(plant.object_v + 3).noalias() = R.transpose() * w->tail<3>();
      }
      else
        t.segment<6>(plant.object_v).setZero();
      // The block-wise solve falls back to Pinocchio's KKT factorization where an arm's
      // block is not positive definite (a singular arm), which constraintDynamics
      // handles as well as it can; counted, so that it is never silent.
      if (plant.blockwise)
      {
        ++data.blockwise_solves;
        if (blockwiseDynamics(plant, data, q, v, t))
          return R;
        ++data.blockwise_fallbacks;
      }
      pinocchio::constraintDynamics(
        plant.model, data.pin_data, q, v, t, data.active_models, data.active_datas, data.prox);
      return R;
    }
  } // namespace

  const PlantAcceleration & forwardDynamics(
    const PlantModel & plant,
    PlantData & data,
    const VectorXd & q,
    const VectorXd & v,
    const VectorXd & tau,
    const Vector6d * object_wrench_W,
    bool wrenches)
  {
    const Matrix3d R = solve(plant, data, q, v, tau, object_wrench_W);
    PlantAcceleration & acc = data.acc;
    acc.a = data.pin_data.ddq;
    acc.wrench_O.setZero();
    acc.wrench_E.setZero();
    if (!wrenches)
      return acc;
    std::size_t k = 0;
    for (std::size_t i = 0; i < data.active.size(); ++i)
    {
      if (!data.active[i])
        continue;
      // On the arm side, in the object frame at O.
      const pinocchio::Force & lam = data.active_datas[k++].contact_force;
      const Vector3d F = -(R * lam.linear());
      const Vector3d n_O = -(R * lam.angular());
      // wrench_O = J_Oi^T wrench_E <=> same force, moment n_E = n_O + p_EO_W x F.
      const Vector3d p = R * plant.p_EO_O[i];
      const Vector3d pxF(p[1] * F[2] - p[2] * F[1], p[2] * F[0] - p[0] * F[2], p[0] * F[1] - p[1] * F[0]);
      const Eigen::Index r = static_cast<Eigen::Index>(i);
      acc.wrench_O.row(r).head<3>() = F.transpose();
      acc.wrench_O.row(r).tail<3>() = n_O.transpose();
      acc.wrench_E.row(r).head<3>() = F.transpose();
      acc.wrench_E.row(r).tail<3>() = (n_O + pxF).transpose();
    }
    return acc;
  }

  const VectorXd & constrainedAcceleration(
    const PlantModel & plant,
    PlantData & data,
    const VectorXd & q,
    const VectorXd & v,
    const VectorXd & tau,
    const Vector6d * object_wrench_W)
  {
    solve(plant, data, q, v, tau, object_wrench_W);
    return data.pin_data.ddq;
  }

  std::pair<double, double>
  constraintResidual(const PlantModel & plant, PlantData & data, const VectorXd & q)
  {
    checkSize(q.size(), plant.model.nq, "q");
    if (data.active_models.empty())
      return {0.0, 0.0};
    pinocchio::impl::forwardKinematics(plant.model, data.pin_data, RefC(q));
    double pos = 0.0, rot = 0.0;
    for (const RigidConstraintModel & cm : data.active_models)
    {
      const SE3 e = graspError(cm, data.pin_data);
      pos = std::max(pos, e.translation().norm());
      rot = std::max(rot, pinocchio::log3(e.rotation()).norm());
    }
    return {pos, rot};
  }

  void projectToConstraints(
    const PlantModel & plant, PlantData & data, VectorXd & q, VectorXd & v, double tol, int max_iter)
  {
    checkSize(q.size(), plant.model.nq, "q");
    checkSize(v.size(), plant.model.nv, "v");
    if (data.active_models.empty())
      return;
    if (plant.blockwise)
    {
      blockwiseProjection(plant, data, q, v, tol, max_iter);
      return;
    }
    bool factored = false;
    for (int it = 0; it < max_iter; ++it)
    {
      graspResiduals(plant, data, q);
      if (data.residual.cwiseAbs().maxCoeff() < tol)
        break;
      constraintJacobian(plant, data, q);
      factor(data);
      factored = true;
      // Minimum-norm Gauss-Newton step dq = J_c^+ r.
      data.lam = data.residual;
      data.llt.solveInPlace(data.lam);
      data.dq.noalias() = data.Jc.transpose() * data.lam;
      pinocchio::integrate(plant.model, q, data.dq, data.q_tmp);
      q = data.q_tmp;
    }
    // The velocity projection reuses the last factorization: after a step of size ~1e-9
    // the Jacobian changes by far less than the tolerance.
    if (!factored)
    {
      constraintJacobian(plant, data, q);
      factor(data);
    }
    data.Jv.noalias() = data.Jc * v;
    data.llt.solveInPlace(data.Jv);
    data.dq.noalias() = data.Jc.transpose() * data.Jv;
    v -= data.dq;
  }

} // namespace coopmanip
