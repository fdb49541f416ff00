// Mirror of coopmanip/control/impedance.py (see include/coopmanip/control/impedance.hpp).
#include "coopmanip/control/impedance.hpp"

#include <pinocchio/spatial/explog.hpp>

namespace coopmanip
{
  namespace control
  {
    ImpedanceController::ImpedanceController(AgentContext ctx_, ImpedanceControllerParams params_)
    : ctx(std::move(ctx_))
    , params(std::move(params_))
    , X_OE(ctx.X_EO.inverse())
    {
      if (!ctx.desired)
        throw std::invalid_argument(
          format("agent %d: the impedance controller needs a desired trajectory", ctx.index));
    }

    ImpedanceControllerData ImpedanceController::createData() const
    {
      return ImpedanceControllerData(*this);
    }

    ImpedanceControllerData::ImpedanceControllerData(const ImpedanceController & c)
    : obs(c.ctx)
    , tau(VectorXd::Zero(c.ctx.arm.nv()))
    {
      out.e.setZero();
      out.u = VectorXd::Zero(c.ctx.dim());
      w.setZero();
      v_Ed.setZero();
      v_E.setZero();
      g_O.setZero();
      tmp6.setZero();
      tmp_k = VectorXd::Zero(c.ctx.dim());
      tmp_tau = VectorXd::Zero(c.ctx.arm.nv());
      Jt = MatrixXd::Zero(c.ctx.dim(), c.ctx.arm.nv());
    }

    bool initialize(const ImpedanceController &, ImpedanceControllerData & d, double,
                    const Eigen::Ref<const VectorXd> &, const Eigen::Ref<const VectorXd> &)
    {
      d.stop.clear();
      return true;
    }

    bool step(const ImpedanceController & c, ImpedanceControllerData & d, double t,
              const Eigen::Ref<const VectorXd> & q, const Eigen::Ref<const VectorXd> & dq)
    {
      const AgentContext & ctx = c.ctx;
      const TaskSpace & P = ctx.arm.task;
      d.stop.clear();
      AgentObservation & o = d.obs;
      observe(ctx, o, t, q, dq);
      const DesiredState & ds = *o.desired;
      const SE3 X_WE = o.X_WO * c.X_OE;
      const SE3 X_WEd = SE3(ds.R, ds.p) * c.X_OE;
      const Vector3d w_d = ds.v.tail<3>();
      d.v_Ed.head<3>() = ds.v.head<3>() + w_d.cross(X_WEd.translation() - ds.p);
      d.v_Ed.tail<3>() = w_d;
      d.out.e.head<3>() = X_WEd.translation() - X_WE.translation();
      const Matrix3d R_err = X_WEd.rotation() * X_WE.rotation().transpose();
      d.out.e.tail<3>() = pinocchio::log3(R_err);
      d.v_E.noalias() = o.J * o.dq;
      d.w = c.params.K.cwiseProduct(d.out.e) + c.params.D.cwiseProduct(d.v_Ed - d.v_E);
      d.g_O = objectGravity(ctx.theta_O, o.X_WO.rotation(), ctx.gravity_W);
      d.tmp6.noalias() = o.J_M * d.g_O;
      d.w += d.tmp6;
      taskVec(P, d.w, d.out.u);
      gravityPlusTaskTorque(ctx, o, d);
      return true;
    }
  } // namespace control
} // namespace coopmanip
