// Mirror of coopmanip/sim/blockwise.py (see include/coopmanip/blockwise.hpp).
#include "coopmanip/blockwise.hpp"

#include <algorithm>

#include "pinocchio_algorithms.hpp"

namespace coopmanip
{
  namespace
  {
    typedef Eigen::Ref<const VectorXd> RefC;
    typedef pinocchio::Motion Motion;
    typedef Eigen::Matrix<double, 6, 6> Matrix6d;

    /// Weld frames and Jacobian blocks of the active grasps from data.oMi and the
    /// world-frame joint Jacobian data.J (both left by crba(WORLD) and by
    /// computeJointJacobians). Pinocchio's LOCAL CONTACT_6D Jacobian is
    /// Ad(oMc1^-1) (oJ_1 - oJ_2): A_i on the arm's columns, B_i on the object's.
    void weldJacobians(const PlantModel & plant, PlantData & data)
    {
      const pinocchio::Data & d = data.pin_data;
      for (std::size_t i = 0; i < plant.arms.size(); ++i)
      {
        if (!data.active[i])
          continue;
        BlockwiseArm & w = data.blockwise.arms[i];
        const RigidConstraintModel & cm = plant.constraints[i];
        w.oMc1 = d.oMi[cm.joint1_id] * cm.joint1_placement;
        const Matrix6d Ad = w.oMc1.toActionMatrixInverse();
        w.A.noalias() = Ad * d.J.middleCols(plant.v_start[i], plant.arms[i].nv());
        for (int c : plant.off_support[i])
          w.A.col(c).setZero();
        w.B.noalias() = -Ad * d.J.middleCols<6>(plant.object_v);
      }
    }

    /// Factor the projection's blocks: D_i = A_i A_i^T + ridge, S = I + sum B_i^T D_i^-1 B_i.
    /// The ridge is projectToConstraints' 1e-12 max(1, tr(J_c J_c^T) / m) on the whole
    /// diagonal, which lands on the D_i blocks alone.
    void factorProjection(const PlantModel & plant, PlantData & data)
    {
      BlockwiseData & bw = data.blockwise;
      double trace = 0.0;
      std::size_t m = 0;
      for (std::size_t i = 0; i < plant.arms.size(); ++i)
        if (data.active[i])
        {
          trace += bw.arms[i].A.squaredNorm() + bw.arms[i].B.squaredNorm();
          m += 6;
        }
      const double ridge = 1e-12 * std::max(1.0, trace / static_cast<double>(m));
      bw.S.setIdentity();
      for (std::size_t i = 0; i < plant.arms.size(); ++i)
      {
        if (!data.active[i])
          continue;
        BlockwiseArm & w = bw.arms[i];
        Matrix6d D;
        D.noalias() = w.A * w.A.transpose();
        D.diagonal().array() += ridge;
        w.D_llt.compute(D);
        if (w.D_llt.info() != Eigen::Success)
          throw LinAlgError("project_to_constraints: J_c J_c^T is not positive definite");
        w.Dinv_B = w.D_llt.solve(w.B);
        bw.S.noalias() += w.B.transpose() * w.Dinv_B;
      }
      bw.S_llt.compute(bw.S);
    }

    /// dq = J_c^T (J_c J_c^T)^-1 r for the stacked residual r (6 per active grasp, in
    /// data.residual), with the factors of factorProjection: z = S^-1 sum B_i^T D_i^-1 r_i
    /// is the object's step and x_i = D_i^-1 (r_i - B_i z) gives the arm's A_i^T x_i.
    void solveProjection(const PlantModel & plant, PlantData & data, const VectorXd & r)
    {
      BlockwiseData & bw = data.blockwise;
      data.dq.setZero();
      bw.s.setZero();
      Eigen::Index k = 0;
      for (std::size_t i = 0; i < plant.arms.size(); ++i)
        if (data.active[i])
        {
          BlockwiseArm & w = bw.arms[i];
          w.Dinv_e = w.D_llt.solve(r.segment<6>(6 * k++));
          bw.s.noalias() += w.B.transpose() * w.Dinv_e;
        }
      bw.a_O = bw.S_llt.solve(bw.s);
      data.dq.segment<6>(plant.object_v) = bw.a_O;
      for (std::size_t i = 0; i < plant.arms.size(); ++i)
        if (data.active[i])
        {
          BlockwiseArm & w = bw.arms[i];
          w.f.noalias() = w.Dinv_e - w.Dinv_B * bw.a_O;
          data.dq.segment(plant.v_start[i], plant.arms[i].nv()).noalias() = w.A.transpose() * w.f;
        }
    }
  } // namespace

  BlockwiseArm::BlockwiseArm(int nv)
  : M_llt(nv)
  , A(Matrix6Xd::Zero(6, nv))
  , B(Matrix6d::Zero())
  , Minv_At(MatrixXd::Zero(nv, 6))
  , b(VectorXd::Zero(nv))
  , Minv_b(VectorXd::Zero(nv))
  , Dinv_B(Matrix6d::Zero())
  , rhs(Vector6d::Zero())
  , Dinv_e(Vector6d::Zero())
  , f(Vector6d::Zero())
  , oMc1(SE3::Identity())
  {
  }

  bool blockwiseEligible(const PlantModel & plant)
  {
    if (plant.planar())
      return false;
    for (const ArmModel & arm : plant.arms)
      if (arm.nv() < 6)
        return false;
    return true;
  }

  namespace
  {
    /// World-frame spatial velocity of joint j, as constraintDynamics' ov.
    Motion worldVelocity(const pinocchio::Data & d, pinocchio::JointIndex j)
    {
      return Motion(d.oMi[j].act(d.v[j]));
    }

    /// World-frame velocity-product acceleration of joint j, no gravity, as constraintDynamics' oa.
    Motion worldDrift(const pinocchio::Model & m, const pinocchio::Data & d, pinocchio::JointIndex j)
    {
      return Motion(d.oMi[j].act(d.a_gf[j]) + m.gravity);
    }

    /// Arm i's weld acceleration target w.rhs, term by term as constraintDynamics (LOCAL 6D).
    void weldTarget(const PlantModel & plant, PlantData & data, std::size_t i, const Motion & ov_O,
                    const Motion & oa_O)
    {
      const pinocchio::Model & m = plant.model;
      const pinocchio::Data & d = data.pin_data;
      BlockwiseArm & w = data.blockwise.arms[i];
      const RigidConstraintModel & cm = plant.constraints[i];
      const SE3 oMc2 = d.oMi[cm.joint2_id] * cm.joint2_placement;
      const SE3 c1Mc2 = w.oMc1.actInv(oMc2);
      const Motion vc1 = w.oMc1.actInv(worldVelocity(d, cm.joint1_id));
      const Motion vc2_in_1 = c1Mc2.act(oMc2.actInv(ov_O));
      const Motion v_err = vc1 - vc2_in_1;
      const Motion drift1 = w.oMc1.actInv(worldDrift(m, d, cm.joint1_id)) + v_err.cross(vc2_in_1);
      const Motion drift2 = w.oMc1.actInv(oa_O);
      const auto & bp = cm.m_baumgarte_parameters;
      w.rhs = (drift2 - drift1).toVector() + bp.Kp * pinocchio::log6(c1Mc2).toVector()
              - bp.Kd * v_err.toVector();
    }

    /// Arm i's block: M_i^-1 A^T, D = A M_i^-1 A^T, D^-1 B and D^-1 e, added to the object's
    /// Schur complement S and its right-hand side s; false when D is not positive definite.
    bool weldBlock(PlantData & data, std::size_t i)
    {
      BlockwiseData & bw = data.blockwise;
      BlockwiseArm & w = bw.arms[i];
      w.Minv_At = w.A.transpose();
      w.M_llt.solveInPlace(w.Minv_At);
      Matrix6d D;
      D.noalias() = w.A * w.Minv_At;
      w.D_llt.compute(D);
      if (w.D_llt.info() != Eigen::Success)
        return false;
      Vector6d e = w.rhs;
      e.noalias() -= w.A * w.Minv_b;
      w.Dinv_B = w.D_llt.solve(w.B);
      w.Dinv_e = w.D_llt.solve(e);
      bw.S.noalias() += w.B.transpose() * w.Dinv_B;
      bw.s.noalias() += w.B.transpose() * w.Dinv_e;
      return true;
    }

    /// The arms' accelerations and weld forces from the object's acceleration bw.a_O.
    void backSubstitute(const PlantModel & plant, PlantData & data)
    {
      BlockwiseData & bw = data.blockwise;
      VectorXd & a = data.pin_data.ddq;
      a.segment<6>(plant.object_v) = bw.a_O;
      std::size_t k = 0;
      for (std::size_t i = 0; i < plant.arms.size(); ++i)
      {
        BlockwiseArm & w = bw.arms[i];
        const int vs = plant.v_start[i], n = plant.arms[i].nv();
        if (!data.active[i])
        {
          a.segment(vs, n) = w.Minv_b;
          continue;
        }
        w.f.noalias() = w.Dinv_e - w.Dinv_B * bw.a_O;
        a.segment(vs, n) = w.Minv_b;
        a.segment(vs, n).noalias() += w.Minv_At * w.f;
        data.active_datas[k++].contact_force = pinocchio::Force(w.f);
      }
    }
  } // namespace

  bool blockwiseDynamics(
    const PlantModel & plant, PlantData & data, const VectorXd & q, const VectorXd & v,
    const VectorXd & tau)
  {
    const pinocchio::Model & m = plant.model;
    pinocchio::Data & d = data.pin_data;
    BlockwiseData & bw = data.blockwise;
    // M (upper triangle, armature included), oMi and the world joint Jacobian; then nle,
    // the local velocities v and the local accelerations a_gf of the velocity terms
    // minus gravity.
    pinocchio::crba(m, d, RefC(q), pinocchio::Convention::WORLD);
    pinocchio::impl::nonLinearEffects(m, d, RefC(q), RefC(v));
    weldJacobians(plant, data);

    const int ov = plant.object_v;
    const Motion ov_O = worldVelocity(d, plant.object_joint), oa_O = worldDrift(m, d, plant.object_joint);
    bw.S = d.M.block<6, 6>(ov, ov).selfadjointView<Eigen::Upper>();
    bw.s = tau.segment<6>(ov) - d.nle.segment<6>(ov);
    for (std::size_t i = 0; i < plant.arms.size(); ++i)
    {
      BlockwiseArm & w = bw.arms[i];
      const int vs = plant.v_start[i], n = plant.arms[i].nv();
      w.M_llt.compute(d.M.block(vs, vs, n, n).selfadjointView<Eigen::Upper>());
      if (w.M_llt.info() != Eigen::Success)
        return false;
      w.b = tau.segment(vs, n) - d.nle.segment(vs, n);
      w.Minv_b = w.M_llt.solve(w.b);
      if (!data.active[i])
        continue;
      weldTarget(plant, data, i, ov_O, oa_O);
      if (!weldBlock(data, i))
        return false;
    }
    bw.S_llt.compute(bw.S);
    if (bw.S_llt.info() != Eigen::Success)
      return false;
    bw.a_O = bw.S_llt.solve(bw.s);
    backSubstitute(plant, data);
    return true;
  }

  void blockwiseProjection(
    const PlantModel & plant, PlantData & data, VectorXd & q, VectorXd & v, double tol,
    int max_iter)
  {
    const pinocchio::Model & m = plant.model;
    pinocchio::Data & d = data.pin_data;
    bool factored = false;
    for (int it = 0; it < max_iter; ++it)
    {
      pinocchio::impl::forwardKinematics(m, d, RefC(q));
      std::size_t k = 0;
      for (const RigidConstraintModel & cm : data.active_models)
      {
        const SE3 c1Mc2 = (d.oMi[cm.joint1_id] * cm.joint1_placement)
                            .actInv(d.oMi[cm.joint2_id] * cm.joint2_placement);
        data.residual.segment<6>(6 * static_cast<Eigen::Index>(k++)) = pinocchio::log6(c1Mc2).toVector();
      }
      if (data.residual.cwiseAbs().maxCoeff() < tol)
        break;
      pinocchio::impl::computeJointJacobians(m, d, RefC(q));
      weldJacobians(plant, data);
      factorProjection(plant, data);
      factored = true;
      solveProjection(plant, data, data.residual);
      pinocchio::integrate(m, q, data.dq, data.q_tmp);
      q = data.q_tmp;
    }
    // As projectToConstraints: the velocity projection reuses the last factorization.
    if (!factored)
    {
      pinocchio::impl::computeJointJacobians(m, d, RefC(q));
      weldJacobians(plant, data);
      factorProjection(plant, data);
    }
    std::size_t k = 0;
    for (std::size_t i = 0; i < plant.arms.size(); ++i)
      if (data.active[i])
      {
        const BlockwiseArm & w = data.blockwise.arms[i];
        data.Jv.segment<6>(6 * static_cast<Eigen::Index>(k++)).noalias() =
          w.A * v.segment(plant.v_start[i], plant.arms[i].nv()) + w.B * v.segment<6>(plant.object_v);
      }
    solveProjection(plant, data, data.Jv);
    v -= data.dq;
  }
} // namespace coopmanip
