// The fused task-space Slotine-Li regressor (see include/coopmanip/control/regressor.hpp).
#include "coopmanip/control/regressor.hpp"

#include <algorithm>
#include <limits>
#include <string>

#include <Eigen/LU>

#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/regressor.hpp>

namespace coopmanip
{
  namespace control
  {
    namespace
    {
      typedef pinocchio::Motion Motion;
      typedef Eigen::Matrix<double, 6, 10> Matrix6x10;

      /// Spatial cross product a x b of [linear; angular] motions.
      inline Vector6d motionCross(const Vector6d & a, const Vector6d & b)
      {
        const Vector3d al = a.head<3>(), aw = a.tail<3>(), bl = b.head<3>(), bw = b.tail<3>();
        Vector6d out;
        out.head<3>() = aw.cross(bl) + al.cross(bw);
        out.tail<3>() = aw.cross(bw);
        return out;
      }
    } // namespace

    bool fusedRegressorApplies(const ArmModel & arm)
    {
      static const char * ok[] = {"JointModelRX",
                                  "JointModelRY",
                                  "JointModelRZ",
                                  "JointModelRevoluteUnaligned",
                                  "JointModelRUBX",
                                  "JointModelRUBY",
                                  "JointModelRUBZ",
                                  "JointModelRevoluteUnboundedUnaligned",
                                  "JointModelPX",
                                  "JointModelPY",
                                  "JointModelPZ",
                                  "JointModelPrismaticUnaligned"};
      const pinocchio::Model & m = arm.model;
      for (int j = 1; j < m.njoints; ++j)
      {
        if (m.nvs[static_cast<std::size_t>(j)] != 1)
          return false;
        const std::string name = m.joints[static_cast<std::size_t>(j)].shortname();
        bool found = false;
        for (const char * n : ok)
          found = found || name == n;
        if (!found)
          return false;
      }
      return true;
    }

    TaskRegressorData::TaskRegressorData(const ArmModel & arm)
    : fused(fusedRegressorApplies(arm))
    , J_inv(MatrixXd::Zero(arm.nv(), arm.task.dim()))
    , Jdot(MatrixXd::Zero(arm.task.dim(), arm.nv()))
    , Y(MatrixXd::Zero(arm.nv(), arm.nparams()))
    , Y_task(MatrixXd::Zero(arm.task.dim(), arm.nparams()))
    , qd_r(VectorXd::Zero(arm.nv()))
    , qdd_r(VectorXd::Zero(arm.nv()))
    , tmp_k(VectorXd::Zero(arm.task.dim()))
    , tmp_k2(VectorXd::Zero(arm.task.dim()))
    , lu(arm.task.dim())
    , ov_r(static_cast<std::size_t>(arm.model.njoints), Vector6d::Zero())
    , acc(static_cast<std::size_t>(arm.model.njoints), Vector6d::Zero())
    {
    }

    const MatrixXd & fusedJointRegressor(const ArmModel & arm, ArmData & data, TaskRegressorData & rd,
                                         const VectorXd & v, const VectorXd & v_r, const VectorXd & a_r)
    {
      const pinocchio::Model & m = arm.model;
      const pinocchio::Data & d = data.pin_data;
      // a_gf(0) = -gravity, as in computeJointTorqueRegressor.
      rd.acc[0] = -m.gravity.toVector();
      rd.ov_r[0].setZero();
      rd.Y.setZero();
      const Motion zero = Motion::Zero();
      Matrix6x10 Ba, Bp, Bm, B, W;
      for (int i = 1; i < m.njoints; ++i)
      {
        const std::size_t si = static_cast<std::size_t>(i);
        const std::size_t p = static_cast<std::size_t>(m.parents[si]);
        const int iv = m.idx_vs[si];
        const Vector6d Jc = d.J.col(iv);
        // world velocity of qdot_r, and the polarized acceleration (gravity included)
        rd.ov_r[si] = rd.ov_r[p] + Jc * v_r[iv];
        const Vector6d dJc = d.dJ.col(iv);
        const Vector6d quad = dJc * v_r[iv] + motionCross(rd.ov_r[si], Jc) * v[iv];
        rd.acc[si] = rd.acc[p] + Jc * a_r[iv] + 0.5 * quad;
        // body regressor in body axes
        const pinocchio::SE3 & oMi = d.oMi[si];
        const Motion & vB = d.v[si];
        const Motion rB = oMi.actInv(Motion(rd.ov_r[si]));
        const Motion aB = oMi.actInv(Motion(rd.acc[si]));
        pinocchio::bodyRegressor(zero, aB, Ba);
        pinocchio::bodyRegressor(Motion(vB + rB), zero, Bp);
        pinocchio::bodyRegressor(Motion(vB - rB), zero, Bm);
        B = Ba + 0.25 * (Bp - Bm);
        // to world axes (force set): [R f; R n + p x R f]
        const Matrix3d & R = oMi.rotation();
        W.topRows<3>().noalias() = R * B.topRows<3>();
        W.bottomRows<3>().noalias() = R * B.bottomRows<3>();
        W.bottomRows<3>().noalias() += skew(oMi.translation()) * W.topRows<3>();
        // every joint supporting body i
        for (std::size_t j = si; j > 0; j = static_cast<std::size_t>(m.parents[j]))
        {
          const int jv = m.idx_vs[j];
          rd.Y.block<1, 10>(jv, 10 * (i - 1)).noalias() = d.J.col(jv).transpose() * W;
        }
      }
      rd.Y.rightCols(m.nv) = a_r.asDiagonal();
      return rd.Y;
    }

    void taskRegressorTerms(const ArmModel & arm, ArmData & data, TaskRegressorData & rd, const MatrixXd & J,
                            const VectorXd & q, const VectorXd & v, const VectorXd & v_r, const VectorXd & a_r)
    {
      if (!rd.fused)
      {
        rd.Y_task = taskRegressor(arm, data, q, v, v_r, a_r);
        return;
      }
      squareInverse(arm, rd.lu, J, rd.J_inv);
      // computeJointJacobiansTimeVariation(q, v): Jdot of the end effector, and the oMi, v,
      // ov, J, dJ the regressor reads (eeJacobianDot without the update of every frame).
      const pinocchio::Model & m = arm.model;
      pinocchio::Data & d = data.pin_data;
      pinocchio::computeJointJacobiansTimeVariation(
        m, d, Eigen::Ref<const VectorXd>(q), Eigen::Ref<const VectorXd>(v));
      pinocchio::updateFramePlacement(m, d, arm.ee_frame_id);
      data.dJ_WE_W.setZero();
      pinocchio::getFrameJacobianTimeVariation(m, d, arm.ee_frame_id, pinocchio::LOCAL_WORLD_ALIGNED, data.dJ_WE_W);
      arm.task.rowsOf(data.dJ_WE_W, rd.Jdot);
      // qdot_r = J^-1 v_r, qddot_r = J^-1 (a_r - Jdot qdot_r)
      rd.qd_r.noalias() = rd.J_inv * v_r;
      rd.tmp_k2.noalias() = rd.Jdot * rd.qd_r;
      rd.tmp_k = a_r - rd.tmp_k2;
      rd.qdd_r.noalias() = rd.J_inv * rd.tmp_k;
      fusedJointRegressor(arm, data, rd, v, rd.qd_r, rd.qdd_r);
    }

    const MatrixXd & fusedTaskRegressor(const ArmModel & arm, ArmData & data, TaskRegressorData & rd,
                                        const MatrixXd & J, const VectorXd & q, const VectorXd & v,
                                        const VectorXd & v_r, const VectorXd & a_r)
    {
      taskRegressorTerms(arm, data, rd, J, q, v, v_r, a_r);
      if (rd.fused)
        rd.Y_task.noalias() = rd.J_inv.transpose() * rd.Y;
      return rd.Y_task;
    }
  } // namespace control
} // namespace coopmanip
