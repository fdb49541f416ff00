// Mirror of coopmanip/control/common.py, the conventions of coopmanip/conventions.py and
// the object terms of coopmanip/models/object.py (see include/coopmanip/control/common.hpp).
//
// Evaluation orders follow the numpy expressions (left to right, the same grouping), so
// that the results agree with the Python reference to round-off; elementwise
// transcendental functions are libm's (std::exp, std::log, ...), as numpy's, not Eigen's
// vectorized approximations.
#include "coopmanip/control/common.hpp"
#include "coopmanip/control/law.hpp"

#include <cmath>
#include <cstdarg>
#include <cstdio>
#include <limits>

#include <Eigen/Geometry>
#include <Eigen/LU>

#include <pinocchio/algorithm/joint-configuration.hpp>

namespace coopmanip
{
  namespace control
  {
    // --- conventions ---------------------------------------------------------------------

    Matrix3d skew(const Vector3d & a)
    {
      Matrix3d S;
      S << 0.0, -a[2], a[1], a[2], 0.0, -a[0], -a[1], a[0], 0.0;
      return S;
    }

    namespace
    {
      /// conventions.cross: a x b, component by component.
      inline Vector3d cross(const Vector3d & a, const Vector3d & b)
      {
        return Vector3d(a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]);
      }

      /// e1 @ e2 for 3-vectors, summed left to right.
      inline double dot3(const Vector3d & a, const Vector3d & b)
      {
        return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
      }

      /// 1-norm (largest column sum of absolute values), numpy's norm(A, 1).
      double norm1(const MatrixXd & A)
      {
        return A.cwiseAbs().colwise().sum().maxCoeff();
      }
    } // namespace

    Vector4d quatProduct(const Vector4d & z1, const Vector4d & z2)
    {
      const double p1 = z1[0], p2 = z2[0];
      const Vector3d e1 = z1.tail<3>(), e2 = z2.tail<3>();
      Vector4d out;
      out[0] = p1 * p2 - dot3(e1, e2);
      out.tail<3>() = p1 * e2 + p2 * e1 + cross(e1, e2);
      return out;
    }

    Vector4d quatConjugate(const Vector4d & z)
    {
      return Vector4d(z[0], -z[1], -z[2], -z[3]);
    }

    Vector4d quatFromMatrix(const Matrix3d & R)
    {
      const Eigen::Quaterniond q(R);
      Vector4d z(q.w(), q.x(), q.y(), q.z());
      z /= z.norm();
      return z[0] >= 0.0 ? z : Vector4d(-z);
    }

    Matrix3d eulerRateMatrix(const Vector3d & eta)
    {
      const double th = eta[1], ps = eta[2];
      const double cth = std::cos(th), sth = std::sin(th), cps = std::cos(ps), sps = std::sin(ps);
      Matrix3d T;
      T << cth * cps, -sps, 0.0, cth * sps, cps, 0.0, -sth, 0.0, 1.0;
      return T;
    }

    double wrapAngle(double a)
    {
      // numpy: pi - mod(pi - a, 2 pi), mod with the sign of the divisor (npy_divmod).
      const double b = 2.0 * M_PI;
      const double x = M_PI - a;
      double mod = std::fmod(x, b);
      if (mod != 0.0)
      {
        if ((b < 0) != (mod < 0))
          mod += b;
      }
      else
        mod = std::copysign(0.0, b);
      return M_PI - mod;
    }

    // --- object terms ----------------------------------------------------------------------

    namespace
    {
      typedef Eigen::Matrix<double, 10, 1> Vector10d;

      /// _h_I_world: m, h_W = R h, I_W = R I_O R^T.
      inline void hIWorld(const Vector10d & theta, const Matrix3d & R, Vector3d & h, Matrix3d & I)
      {
        h.noalias() = R * theta.segment<3>(1);
        Matrix3d I_O;
        I_O << theta[4], theta[5], theta[7], theta[5], theta[6], theta[8], theta[7], theta[8], theta[9];
        const Matrix3d RI = R * I_O;
        I.noalias() = RI * R.transpose();
      }

      /// L(a) with I a = L(a) [Ixx, Ixy, Iyy, Ixz, Iyz, Izz].
      inline Eigen::Matrix<double, 3, 6> inertiaMap(const Vector3d & a)
      {
        Eigen::Matrix<double, 3, 6> L;
        const double x = a[0], y = a[1], z = a[2];
        L << x, y, 0.0, z, 0.0, 0.0, 0.0, x, y, 0.0, z, 0.0, 0.0, 0.0, 0.0, x, y, z;
        return L;
      }
    } // namespace

    void objectMassMatrix(const Vector10d & theta, const Matrix3d & R_WO, Matrix6d & M)
    {
      Vector3d h;
      Matrix3d I;
      hIWorld(theta, R_WO, h, I);
      const Matrix3d Sh = skew(h);
      M.topLeftCorner<3, 3>() = theta[0] * Matrix3d::Identity();
      M.topRightCorner<3, 3>() = -Sh;
      M.bottomLeftCorner<3, 3>() = Sh;
      M.bottomRightCorner<3, 3>() = I;
    }

    void objectCoriolisMatrix(const Vector10d & theta, const Matrix3d & R_WO, const Vector6d & v_O, Matrix6d & C)
    {
      Vector3d h;
      Matrix3d I;
      hIWorld(theta, R_WO, h, I);
      const Vector3d pd = v_O.head<3>(), w = v_O.tail<3>();
      const Matrix3d Sw = skew(w), Sh = skew(h);
      const Matrix3d SwSh = Sw * Sh;
      C.setZero();
      C.topRightCorner<3, 3>() = -SwSh;
      C.bottomLeftCorner<3, 3>() = SwSh;
      const Matrix3d SwI = Sw * I;
      const Vector3d Shpd = Sh * pd;
      C.bottomRightCorner<3, 3>() = SwI + skew(Shpd);
    }

    Vector6d objectGravity(const Vector10d & theta, const Matrix3d & R_WO, const Vector3d & gravity_W)
    {
      const Vector3d h = R_WO * theta.segment<3>(1);
      Vector6d g;
      g.head<3>() = -theta[0] * gravity_W;
      // np.cross(h, gravity_W)
      g.tail<3>() = -cross(h, gravity_W);
      return g;
    }

    void objectRegressor(const Matrix3d & R_WO, const Vector6d & v_O, const Vector6d & v_r, const Vector6d & a_r,
                         const Vector3d & gravity_W, Matrix6x10d & Y)
    {
      const Vector3d pd = v_O.head<3>(), w = v_O.tail<3>();
      const Vector3d pdr = v_r.head<3>(), wr = v_r.tail<3>();
      const Vector3d al = a_r.head<3>() - gravity_W, aa = a_r.tail<3>();
      const Matrix3d Sw = skew(w);
      Y.setZero();
      Y.block<3, 1>(0, 0) = al;
      const Matrix3d Swr = Sw * skew(wr);
      const Matrix3d A_lin = skew(aa) + Swr;
      Y.block<3, 3>(0, 1).noalias() = A_lin * R_WO;
      const Matrix3d Swpdr = Sw * skew(pdr);
      const Matrix3d Swrpd = skew(wr) * skew(pd);
      const Matrix3d A_ang = -skew(al) - Swpdr + Swrpd;
      Y.block<3, 3>(3, 1).noalias() = A_ang * R_WO;
      const Vector3d Rt_aa = R_WO.transpose() * aa, Rt_wr = R_WO.transpose() * wr;
      const Eigen::Matrix<double, 3, 6> RL = R_WO * inertiaMap(Rt_aa);
      const Matrix3d SwR = Sw * R_WO;
      const Eigen::Matrix<double, 3, 6> SwRL = SwR * inertiaMap(Rt_wr);
      Y.block<3, 6>(3, 4) = RL + SwRL;
    }

    // --- offline tables --------------------------------------------------------------------

    DesiredTrajectoryTable::DesiredTrajectoryTable(double t0_, double period_, std::vector<DesiredState> samples_)
    : t0(t0_)
    , period(period_)
    , samples(std::move(samples_))
    {
      if (!(period > 0.0) || !std::isfinite(period) || !std::isfinite(t0))
        throw std::invalid_argument("DesiredTrajectoryTable: t0 must be finite and the period positive");
      if (samples.empty())
        throw std::invalid_argument("DesiredTrajectoryTable: no samples");
    }

    DesiredTrajectoryTable::DesiredTrajectoryTable(const DesiredSinusoid & s)
    : t0(0.0)
    , period(0.0)
    , analytic(true)
    , sinusoid(s)
    {
      if (!(s.offset.allFinite() && s.amplitude.allFinite() && s.omega.allFinite() && s.phase.allFinite()))
        throw std::invalid_argument("DesiredTrajectoryTable: the sinusoid's coefficients must be finite");
    }

    void sampleSinusoid(const DesiredSinusoid & s, double t, DesiredState & out)
    {
      Vector6d x, xd, xdd;
      for (int k = 0; k < 6; ++k)
      {
        const double arg = s.omega[k] * t + s.phase[k];
        const double sn = std::sin(arg), cs = std::cos(arg);
        x[k] = s.offset[k] + s.amplitude[k] * sn;
        xd[k] = s.amplitude[k] * s.omega[k] * cs;
        xdd[k] = -s.amplitude[k] * s.omega[k] * s.omega[k] * sn;
      }
      out.t = t;
      out.p = x.head<3>();
      out.eta = x.tail<3>();
      out.eta_dot = xd.tail<3>();
      const double ph = out.eta[0], th = out.eta[1], ps = out.eta[2];
      const double thd = xd[4], psd = xd[5];
      const double cth = std::cos(th), sth = std::sin(th), cps = std::cos(ps), sps = std::sin(ps);
      const double cph = std::cos(ph), sph = std::sin(ph);
      Matrix3d T, Td;  // conventions.euler_rate_matrix and its derivative
      T << cth * cps, -sps, 0.0, cth * sps, cps, 0.0, -sth, 0.0, 1.0;
      Td << -sth * cps * thd - cth * sps * psd, -cps * psd, 0.0, -sth * sps * thd + cth * cps * psd, -sps * psd, 0.0,
        -cth * thd, 0.0, 0.0;
      out.v.head<3>() = xd.head<3>();
      out.v.tail<3>() = T * xd.tail<3>();
      out.a.head<3>() = xdd.head<3>();
      out.a.tail<3>() = T * xdd.tail<3>() + Td * xd.tail<3>();
      out.R << cps * cth, cps * sth * sph - sps * cph, cps * sth * cph + sps * sph, sps * cth,
        sps * sth * sph + cps * cph, sps * sth * cph - cps * sph, -sth, cth * sph, cth * cph;
      Eigen::Quaterniond z(out.R);
      z.normalize();
      if (z.w() < 0)
        z.coeffs() = -z.coeffs();
      out.quat << z.w(), z.x(), z.y(), z.z();
    }

    int DesiredTrajectoryTable::index(double t) const
    {
      if (analytic)
        throw std::logic_error("DesiredTrajectoryTable: an analytic trajectory has no grid index");
      const double x = (t - t0) / period;
      if (std::isfinite(x))
      {
        const double kr = std::round(x);
        if (kr >= 0.0 && kr < static_cast<double>(samples.size()))
        {
          const int k = static_cast<int>(kr);
          if (std::abs(t - (t0 + k * period)) <= 1e-9 * period)
            return k;
          throw std::out_of_range(format(
            "desired trajectory table: t = %.12g s is not on the control grid t0 + k T "
            "(t0 = %.12g s, T = %.12g s; nearest k = %d is %.3g s away)",
            t, t0, period, k, t - (t0 + k * period)));
        }
      }
      throw std::out_of_range(format(
        "desired trajectory table: t = %.12g s is outside the table [%.12g, %.12g] s (%d samples, T = %.12g s); "
        "compile the controller with a larger t_end",
        t, t0, t0 + (static_cast<double>(samples.size()) - 1.0) * period, size(), period));
    }

    const DistributionEpoch & DistributionSchedule::at(double t) const
    {
      // AgentDistribution.block: the failures with tf <= t + 1e-12 are known.
      std::size_t e = epochs.size() - 1;
      while (e > 0 && !(epochs[e].start <= t + 1e-12))
        --e;
      return epochs[e];
    }

    // --- the agent ---------------------------------------------------------------------------

    AgentContext::AgentContext(int index_, ArmModel arm_, const SE3 & X_EO_, const Vector3d & p_EO_O_,
                               const Eigen::Matrix<double, 10, 1> & theta_O_, const Vector3d & gravity_W_,
                               std::shared_ptr<const DesiredTrajectoryTable> desired_,
                               DistributionSchedule distribution_)
    : index(index_)
    , arm(std::move(arm_))
    , X_EO(X_EO_)
    , p_EO_O(p_EO_O_)
    , theta_O(theta_O_)
    , gravity_W(gravity_W_)
    , desired(std::move(desired_))
    , distribution(std::move(distribution_))
    {
      if (distribution.epochs.empty())
        throw std::invalid_argument("AgentContext: the load-distribution schedule needs at least one epoch");
      for (std::size_t e = 1; e < distribution.epochs.size(); ++e)
        if (!(distribution.epochs[e].start > distribution.epochs[e - 1].start))
          throw std::invalid_argument("AgentContext: load-distribution epochs must start in increasing time order");
    }

    AgentObservation::AgentObservation(const AgentContext & ctx)
    : arm_data(ctx.arm)
    , q(VectorXd::Zero(ctx.arm.nq()))
    , dq(VectorXd::Zero(ctx.arm.nv()))
    , X_WO(SE3::Identity())
    , v_O(Vector6d::Zero())
    , p_EO_W(Vector3d::Zero())
    , J(Matrix6Xd::Zero(6, ctx.arm.nv()))
    , J_O(Matrix6d::Identity())
    , J_O_dot(Matrix6d::Zero())
    , J_M(Matrix6d::Zero())
    , internal(Vector6d::Zero())
    , v_E(Vector6d::Zero())
    {
    }

    void observe(const AgentContext & ctx, AgentObservation & obs, double t, const Eigen::Ref<const VectorXd> & q,
                 const Eigen::Ref<const VectorXd> & dq)
    {
      const ArmModel & arm = ctx.arm;
      if (q.size() != arm.nq() || dq.size() != arm.nv())
        throw std::invalid_argument(format(
          "agent %d: q has %ld and dq %ld entries; the arm has nq = %d, nv = %d", ctx.index, long(q.size()),
          long(dq.size()), arm.nq(), arm.nv()));
      obs.q = q;
      obs.dq = dq;
      // estimate_object
      // eeJacobian (computeFrameJacobian, LOCAL_WORLD_ALIGNED) runs the forward kinematics of
      // the support and sets oMf[ee]: the X_WE eePlacement (framesForwardKinematics) computes,
      // bit for bit, without a second pass and the update of every other frame.
      obs.J = eeJacobian(arm, obs.arm_data, obs.q);
      const SE3 & X_WE = obs.arm_data.pin_data.oMf[arm.ee_frame_id];
      obs.X_WO = X_WE * ctx.X_EO;
      const Matrix3d & R = obs.X_WO.rotation();
      obs.p_EO_W.noalias() = R * ctx.p_EO_O;
      obs.v_E.noalias() = obs.J * obs.dq;
      const Vector3d w = obs.v_E.tail<3>();
      obs.v_O.head<3>() = obs.v_E.head<3>() + cross(w, obs.p_EO_W);
      obs.v_O.tail<3>() = w;
      obs.J_O.setIdentity();
      obs.J_O.topRightCorner<3, 3>() = skew(obs.p_EO_W);
      obs.J_O_dot.setZero();
      obs.J_O_dot.topRightCorner<3, 3>() = skew(cross(w, obs.p_EO_W));
      // the desired state at t
      obs.desired = ctx.desired ? &ctx.desired->at(t, obs.desired_sample) : nullptr;
      // J_Mi(R) = diag(R, R) B diag(R, R)^T, block by block: (R B_ab) R^T
      const DistributionEpoch & ep = ctx.distribution.at(t);
      for (int a = 0; a < 2; ++a)
        for (int b = 0; b < 2; ++b)
        {
          const Matrix3d RB = R * ep.B.block<3, 3>(3 * a, 3 * b);
          obs.J_M.block<3, 3>(3 * a, 3 * b).noalias() = RB * R.transpose();
        }
      obs.has_internal = ctx.distribution.has_internal;
      if (obs.has_internal)
      {
        obs.internal.head<3>().noalias() = R * ep.internal_O.head<3>();
        obs.internal.tail<3>().noalias() = R * ep.internal_O.tail<3>();
      }
    }

    const Vector4d & QuaternionTrack::update(const Vector4d & z_new, const Vector4d * reference)
    {
      const Vector4d * ref = set ? &z : reference;
      if (ref != nullptr && z_new.dot(*ref) < 0)
        z = -z_new;
      else
        z = z_new;
      set = true;
      return z;
    }

    Vector4d quaternionError(const Vector4d & z_d, const Vector4d & z_O)
    {
      return quatProduct(z_d, quatConjugate(z_O));
    }

    Vector4d quaternionErrorRate(const Vector4d & e_zeta, const Vector3d & omega_O, const Vector3d & omega_d)
    {
      const double e_phi = e_zeta[0];
      const Vector3d e_eps = e_zeta.tail<3>();
      const Vector3d e_w = omega_O - omega_d;
      Vector4d out;
      out[0] = 0.5 * dot3(e_eps, e_w);
      const Matrix3d S = skew(e_eps);
      const Matrix3d A = -0.5 * (e_phi * Matrix3d::Identity() + S);
      const Vector3d Aew = A * e_w, Swd = S * omega_d;
      out.tail<3>() = Aew - Swd;
      return out;
    }

    RedundancyData::RedundancyData(const ArmModel & arm)
    : dq_posture(VectorXd::Zero(arm.nv()))
    , tau0(VectorXd::Zero(arm.nv()))
    , Jtau0(VectorXd::Zero(arm.task.dim()))
    , y(VectorXd::Zero(arm.task.dim()))
    , tau(VectorXd::Zero(arm.nv()))
    , JJt(MatrixXd::Zero(arm.task.dim(), arm.task.dim()))
    , ldlt(arm.task.dim())
    {
    }

    const VectorXd & redundancyTorque(const ArmModel & arm, RedundancyData & rd, const MatrixXd & J,
                                      const VectorXd & q, const VectorXd & dq, double k_posture, double k_damping,
                                      const VectorXd & q_posture)
    {
      if (!arm.isRedundant())
      {
        rd.tau.setZero();
        return rd.tau;
      }
      pinocchio::difference(arm.model, q_posture, q, rd.dq_posture);
      rd.tau0 = -k_posture * rd.dq_posture - k_damping * dq;
      // N^T tau0 = tau0 - J^T (J J^T)^-1 J tau0
      rd.JJt.noalias() = J * J.transpose();
      rd.ldlt.compute(rd.JJt);
      rd.Jtau0.noalias() = J * rd.tau0;
      rd.y = rd.ldlt.solve(rd.Jtau0);
      rd.tau = rd.tau0;
      rd.tau.noalias() -= J.transpose() * rd.y;
      return rd.tau;
    }

    // --- stops -----------------------------------------------------------------------------

    const char * stopKindName(StopKind kind)
    {
      switch (kind)
      {
      case StopKind::None:
        return "none";
      case StopKind::InitialErrorOutside:
        return "initial_error_outside";
      case StopKind::IllPosedPitch:
        return "ill_posed_pitch";
      case StopKind::FunnelLeft:
        return "funnel_left";
      case StopKind::SingularConfiguration:
        return "singular_configuration";
      }
      return "unknown";
    }

    const char * coordinateName(const TaskSpace & task, int k)
    {
      static const char * names[6] = {"x", "y", "z", "roll", "pitch", "yaw"};
      return names[task.rows[static_cast<std::size_t>(k)]];
    }

    std::string format(const char * fmt, ...)
    {
      va_list args;
      va_start(args, fmt);
      va_list copy;
      va_copy(copy, args);
      const int n = std::vsnprintf(nullptr, 0, fmt, copy);
      va_end(copy);
      std::string out(n > 0 ? static_cast<std::size_t>(n) : 0u, '\0');
      if (n > 0)
        std::vsnprintf(&out[0], static_cast<std::size_t>(n) + 1, fmt, args);
      va_end(args);
      return out;
    }

    void singularStop(ControllerStop & stop, double t, const std::exception & e, const MatrixXd & J)
    {
      double cond = std::numeric_limits<double>::infinity();
      if (J.rows() == J.cols() && J.rows() > 0)
      {
        const Eigen::PartialPivLU<MatrixXd> lu(J);
        if (!(lu.matrixLU().diagonal().array() == 0.0).any())
          cond = norm1(J) * norm1(lu.inverse());
      }
      stop.kind = StopKind::SingularConfiguration;
      stop.time = t;
      stop.quantity = "cond(J)";
      stop.value = cond;
      stop.message = e.what();
    }

    // --- funnels (law.hpp) -------------------------------------------------------------------

    const char * const kFunnelStartNames[3] = {"given", "abs", "norm"};

    double Funnel::amplitude(double e0_k, double e0_norm) const
    {
      double base = 0.0;
      if (start == FunnelStart::Abs)
        base = std::abs(e0_k);
      else if (start == FunnelStart::Norm)
        base = e0_norm;
      return base + value;
    }

    LawDims::LawDims(const AgentContext & ctx)
    : k(ctx.dim())
    , nq(ctx.arm.nq())
    , nv(ctx.arm.nv())
    , p(ctx.arm.nparams())
    {
    }

    int LawDims::resolve(const char * size, bool & may_be_empty) const
    {
      std::string s(size);
      may_be_empty = !s.empty() && s.back() == '?';
      if (may_be_empty)
        s.pop_back();
      if (s == "k")
        return k;
      if (s == "nq")
        return nq;
      if (s == "nv")
        return nv;
      if (s == "p")
        return p;
      if (!s.empty() && s.find_first_not_of("0123456789") == std::string::npos)
        return std::stoi(s);
      throw std::invalid_argument("parameter size '" + std::string(size) + "': use a number, k, nq, nv or p");
    }
  } // namespace control
} // namespace coopmanip
