// Mirror of coopmanip/control/computed_torque.py (see include/coopmanip/control/computed_torque.hpp).
#include "coopmanip/control/computed_torque.hpp"

namespace coopmanip
{
  namespace control
  {
    ComputedTorque::ComputedTorque(AgentContext ctx_, ComputedTorqueParams params_)
    : ctx(std::move(ctx_))
    , params(std::move(params_))
    {
      if (ctx.arm.isRedundant())
        throw std::invalid_argument(format(
          "agent %d (%s): computed torque needs a square task Jacobian (as many joints as task coordinates); "
          "use PPC for redundant arms",
          ctx.index, ctx.arm.name.c_str()));
      if (!ctx.desired)
        throw std::invalid_argument(format("agent %d: computed torque needs a desired trajectory", ctx.index));
    }

    ComputedTorqueData ComputedTorque::createData() const
    {
      return ComputedTorqueData(*this);
    }

    ComputedTorqueData::ComputedTorqueData(const ComputedTorque & c)
    : obs(c.ctx)
    {
      const int k = c.ctx.dim(), n = c.ctx.arm.nv();
      tau = VectorXd::Zero(n);
      out.e.setZero();
      out.u = VectorXd::Zero(k);
      a.setZero();
      f_O.setZero();
      tmp6.setZero();
      M_O.setZero();
      C_O.setZero();
      v_i = VectorXd::Zero(k);
      a_i = VectorXd::Zero(k);
      tmp_k = VectorXd::Zero(k);
    }

    bool initialize(const ComputedTorque &, ComputedTorqueData & d, double, const Eigen::Ref<const VectorXd> &,
                    const Eigen::Ref<const VectorXd> &)
    {
      d.zO.reset();
      d.zd.reset();
      d.stop.clear();
      return true;
    }

    bool step(const ComputedTorque & c, ComputedTorqueData & d, double t, const Eigen::Ref<const VectorXd> & q,
              const Eigen::Ref<const VectorXd> & dq)
    {
      const AgentContext & ctx = c.ctx;
      const ArmModel & arm = ctx.arm;
      const TaskSpace & P = arm.task;
      d.stop.clear();
      AgentObservation & o = d.obs;
      observe(ctx, o, t, q, dq);
      const DesiredState & ds = *o.desired;
      const Matrix3d & R = o.X_WO.rotation();
      const Vector4d & z_d = d.zd.update(ds.quat);
      const Vector4d zO_new = quatFromMatrix(R);
      const Vector4d & z_O = d.zO.update(zO_new, d.zO.set ? nullptr : &z_d);
      const Vector4d e_z = quaternionError(z_d, z_O);
      // e_eps ~ half the rotation vector from O to d: the factor 2 makes K_p act on angles.
      d.out.e.head<3>() = o.X_WO.translation() - ds.p;
      d.out.e.tail<3>() = -2.0 * e_z.tail<3>();
      d.tmp6 = o.v_O - ds.v;
      d.a = ds.a - c.params.K_d.cwiseProduct(d.tmp6) - c.params.K_p.cwiseProduct(d.out.e);
      // f_O = M_O a + C_O v_O + g_O
      objectMassMatrix(ctx.theta_O, R, d.M_O);
      objectCoriolisMatrix(ctx.theta_O, R, o.v_O, d.C_O);
      d.f_O.noalias() = d.M_O * d.a;
      d.tmp6.noalias() = d.C_O * o.v_O;
      d.f_O += d.tmp6;
      d.f_O += objectGravity(ctx.theta_O, R, ctx.gravity_W);
      const TaskDynamics * tdp;
      try
      {
        tdp = &taskDynamics(arm, o.arm_data, o.q, o.dq);
      }
      catch (const SingularConfigurationError & e)
      {
        singularStop(d.stop, t, e, o.arm_data.td.J);
        return false;
      }
      const TaskDynamics & td = *tdp;
      d.tmp6.noalias() = o.J_O * o.v_O;
      taskVec(P, d.tmp6, d.v_i);
      d.tmp6.noalias() = o.J_O * d.a;
      Vector6d Jdv;
      Jdv.noalias() = o.J_O_dot * o.v_O;
      d.tmp6 += Jdv;
      taskVec(P, d.tmp6, d.a_i);
      // u = P (J_M f_O) + M a_i + C v_i + g
      d.tmp6.noalias() = o.J_M * d.f_O;
      taskVec(P, d.tmp6, d.out.u);
      d.tmp_k.noalias() = td.M * d.a_i;
      d.out.u += d.tmp_k;
      d.tmp_k.noalias() = td.C * d.v_i;
      d.out.u += d.tmp_k;
      d.out.u += td.g;
      if (o.has_internal)
      {
        taskVec(P, o.internal, d.tmp_k);
        d.out.u += d.tmp_k;
      }
      d.tau.noalias() = td.J.transpose() * d.out.u;
      return true;
    }
  } // namespace control
} // namespace coopmanip
