// Pieces every agent control law shares (mirror of coopmanip/control/base.py and
// coopmanip/control/common.py, with the orientation conventions of
// coopmanip/conventions.py and the object terms of coopmanip/models/object.py).
//
// Decentralization is structural, as in Python: an agent is an immutable
// AgentContext (its own arm, its grasp, the nominal object, gravity, and offline
// tables computed once in Python: the desired trajectory sampled on the control grid,
// the load-distribution block and internal-wrench term per announced-failure epoch)
// plus a law's gains; at run time it sees only (t, q_i, qdot_i).
//
// Pinocchio's habits: immutable models, a Data-like scratch/state preallocated once by
// createData(), free functions (model, data, ...). Once the data exists, no function
// of this file or of the laws allocates on the heap (stop messages excepted).
//
// Conventions (conventions.py): quaternions scalar-first [w, x, y, z]; roll-pitch-yaw
// eta = [phi, theta, psi] with R = Rz(psi) Ry(theta) Rx(phi); twists and wrenches
// [linear; angular] in world axes.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include <Eigen/Cholesky>

#include "coopmanip/arm.hpp"

namespace coopmanip
{
  namespace control
  {
    typedef Eigen::Matrix<double, 6, 6> Matrix6d;
    typedef Eigen::Vector4d Vector4d;
    typedef Eigen::Matrix<double, 6, 10> Matrix6x10d;

    // --- conventions (coopmanip/conventions.py) --------------------------------------

    /// S(a) with S(a) b = a x b.
    Matrix3d skew(const Vector3d & a);
    /// z1 (x) z2 for scalar-first quaternions (quat_product).
    Vector4d quatProduct(const Vector4d & z1, const Vector4d & z2);
    /// [phi, -eps] (quat_conjugate).
    Vector4d quatConjugate(const Vector4d & z);
    /// Scalar-first unit quaternion of R with w >= 0 (quat_from_matrix: Eigen's
    /// conversion, which pin.Quaternion(R) runs, then normalized).
    Vector4d quatFromMatrix(const Matrix3d & R);
    /// T(eta) with omega_W = T(eta) eta_dot (euler_rate_matrix).
    Matrix3d eulerRateMatrix(const Vector3d & eta);
    /// Angle wrapped to (-pi, pi] exactly as numpy's pi - mod(pi - a, 2 pi) (wrap_angle).
    double wrapAngle(double a);

    // --- the object's terms (coopmanip/models/object.py), theta_O: 10 parameters ------

    /// M_O (6x6) at orientation R_WO (object_mass_matrix).
    void objectMassMatrix(const Eigen::Matrix<double, 10, 1> & theta, const Matrix3d & R_WO, Matrix6d & M);
    /// C_O(v_O) (6x6), Mdot_O - 2 C_O skew (object_coriolis_matrix).
    void objectCoriolisMatrix(const Eigen::Matrix<double, 10, 1> & theta, const Matrix3d & R_WO,
                              const Vector6d & v_O, Matrix6d & C);
    /// g_O (6): the wrench at O that balances gravity, world axes (object_gravity).
    Vector6d objectGravity(const Eigen::Matrix<double, 10, 1> & theta, const Matrix3d & R_WO,
                           const Vector3d & gravity_W);
    /// Y_O (6x10): Y_O theta_O = M_O a_r + C_O(v_O) v_r + g_O (object_regressor).
    void objectRegressor(const Matrix3d & R_WO, const Vector6d & v_O, const Vector6d & v_r,
                         const Vector6d & a_r, const Vector3d & gravity_W, Matrix6x10d & Y);

    // --- offline tables ---------------------------------------------------------------

    /// One sample of the desired motion, as models/trajectory.py DesiredState holds it.
    /// `quat` is quat_from_matrix(R) (canonical, w >= 0), computed in Python.
    struct DesiredState
    {
      double t;
      Vector3d p;
      Matrix3d R;
      Vector4d quat;
      Vector3d eta, eta_dot;
      Vector6d v, a;
    };

    /// models/trajectory.py EulerSinusoid: x_k(t) = offset_k + amplitude_k sin(omega_k t + phase_k)
    /// for [x, y, z, roll, pitch, yaw] (m, rad); ConstantPose is amplitude 0.
    struct DesiredSinusoid
    {
      Vector6d offset, amplitude, omega, phase;
    };

    /// EulerSinusoid.sample(t) (trajectory._state: omega = T(eta) eta_dot, R = Rz Ry Rx,
    /// quat canonical w >= 0) into `out`.
    void sampleSinusoid(const DesiredSinusoid & s, double t, DesiredState & out);

    /// trajectory.sample(t) on the control grid t_k = t0 + k period, k = 0..n-1,
    /// computed in Python; or (`analytic`) the closed-form sinusoid at any t, for
    /// continuous-time control, whose stages fall anywhere. Immutable; shared by the
    /// agents that use it.
    struct DesiredTrajectoryTable
    {
      double t0, period;
      std::vector<DesiredState> samples;
      bool analytic = false;
      DesiredSinusoid sinusoid;

      DesiredTrajectoryTable(double t0, double period, std::vector<DesiredState> samples);
      explicit DesiredTrajectoryTable(const DesiredSinusoid & sinusoid);

      /// The desired state at t: the table's sample (index(t)), or the sinusoid computed
      /// into `scratch`.
      const DesiredState & at(double t, DesiredState & scratch) const
      {
        if (analytic)
        {
          sampleSinusoid(sinusoid, t, scratch);
          return scratch;
        }
        return samples[static_cast<std::size_t>(index(t))];
      }

      int size() const { return static_cast<int>(samples.size()); }
      /// k = round((t - t0) / period); throws std::out_of_range when t is off the grid by
      /// more than 1e-9 period or outside the table.
      int index(double t) const;
    };

    /// One announced-failure epoch of agent i's load distribution (control/common.py
    /// AgentDistribution with isotropic J*): from `start` on (t + 1e-12 >= start),
    /// J_Mi(R) = diag(R, R) B diag(R, R)^T per 3x3 block (B = 0 after the agent's own
    /// failure) and the internal-wrench term is diag(R, R) internal_O.
    struct DistributionEpoch
    {
      double start;
      Matrix6d B;
      Vector6d internal_O;
    };

    /// The epochs in time order; the first starts at -inf.
    struct DistributionSchedule
    {
      std::vector<DistributionEpoch> epochs;
      bool has_internal = false;  ///< an internal wrench was asked for (else none, Python None)

      const DistributionEpoch & at(double t) const;
    };

    // --- the agent ----------------------------------------------------------------------

    /// Everything agent `index` knows offline (Python: AgentContext, with the tables
    /// precomputed). `desired` may be null (the law then needs none: gravity compensation).
    struct AgentContext
    {
      int index;
      ArmModel arm;
      SE3 X_EO;          ///< the grasp: object frame in the end-effector frame
      Vector3d p_EO_O;   ///< O from E in object axes (Grasp.p_EO_O)
      Eigen::Matrix<double, 10, 1> theta_O;  ///< nominal object parameters (RigidObject.parameters)
      Vector3d gravity_W;
      std::shared_ptr<const DesiredTrajectoryTable> desired;
      DistributionSchedule distribution;

      AgentContext(int index, ArmModel arm, const SE3 & X_EO, const Vector3d & p_EO_O,
                   const Eigen::Matrix<double, 10, 1> & theta_O, const Vector3d & gravity_W,
                   std::shared_ptr<const DesiredTrajectoryTable> desired, DistributionSchedule distribution);

      int dim() const { return arm.task.dim(); }
    };

    /// What agent i knows at t from its own (q_i, qdot_i) and its offline data (Python:
    /// Observation with its ObjectEstimate), plus the arm scratch (AgentObserver.data).
    struct AgentObservation
    {
      explicit AgentObservation(const AgentContext & ctx);

      ArmData arm_data;
      VectorXd q, dq;     ///< copies of the last readings (the arm functions take VectorXd)
      // ObjectEstimate
      SE3 X_WO;
      Vector6d v_O;       ///< [pdot_O; omega_O], world
      Vector3d p_EO_W;
      Matrix6Xd J;        ///< end-effector Jacobian (6 x nv)
      Matrix6d J_O, J_O_dot;
      // Observation
      const DesiredState * desired = nullptr;
      DesiredState desired_sample;  ///< where an analytic trajectory is sampled
      Matrix6d J_M;       ///< load-distribution block, world axes
      bool has_internal = false;
      Vector6d internal;  ///< internal-wrench term, world axes (when has_internal)
      // scratch
      Vector6d v_E;
    };

    /// AgentObserver.__call__: the object estimate, the desired sample at t (when the
    /// context has a table), the block J_Mi and the internal-wrench term.
    void observe(const AgentContext & ctx, AgentObservation & obs, double t,
                 const Eigen::Ref<const VectorXd> & q, const Eigen::Ref<const VectorXd> & dq);

    /// A quaternion kept continuous in sign along a run (QuaternionTrack).
    struct QuaternionTrack
    {
      Vector4d z = Vector4d::Zero();
      bool set = false;

      void reset() { set = false; }
      /// `z_new` canonical (quat_from_matrix); the sign nearest the previous sample, or
      /// nearest `reference` at the first sample when one is given.
      const Vector4d & update(const Vector4d & z_new, const Vector4d * reference = nullptr);
    };

    /// e_zeta = z_d (x) z_O^+ (quaternion_error).
    Vector4d quaternionError(const Vector4d & z_d, const Vector4d & z_O);
    /// [e_phi_dot, e_eps_dot] with world-frame rates (quaternion_error_rate).
    Vector4d quaternionErrorRate(const Vector4d & e_zeta, const Vector3d & omega_O, const Vector3d & omega_d);

    /// Scratch of redundancyTorque.
    struct RedundancyData
    {
      explicit RedundancyData(const ArmModel & arm);
      VectorXd dq_posture, tau0, Jtau0, y, tau;
      MatrixXd JJt;
      Eigen::LDLT<MatrixXd> ldlt;
    };

    /// Null-space torque N^T tau_0, tau_0 = -k_posture (q (-) q_posture) - k_damping qdot,
    /// N^T = I - J^T (J J^T)^-1 J (= I - J^T J^{+T} for a full-rank J; Python forms it with
    /// numpy's pinv). Zero for square arms. `J` is the task Jacobian at q; result in rd.tau.
    const VectorXd & redundancyTorque(const ArmModel & arm, RedundancyData & rd, const MatrixXd & J,
                                      const VectorXd & q, const VectorXd & dq, double k_posture,
                                      double k_damping, const VectorXd & q_posture);

    // --- stops --------------------------------------------------------------------------

    /// Why a law stopped (Python: FunnelViolation / ControllerStop / SingularConfigurationError).
    enum class StopKind
    {
      None,
      InitialErrorOutside,    ///< FunnelViolation from PPCController.initialize (e_s or e_v)
      IllPosedPitch,          ///< FunnelViolation: max |theta_d| + rho_theta(0) >= pi/2
      FunnelLeft,             ///< FunnelViolation during a step
      SingularConfiguration,  ///< SingularConfigurationError from the task-space terms
    };

    const char * stopKindName(StopKind kind);

    /// The stop status of the last initialize/step: kind, time (s), the quantity that
    /// failed (e.g. "e_s[pitch]"), its value and the message Python would raise.
    struct ControllerStop
    {
      StopKind kind = StopKind::None;
      double time = 0.0;
      std::string quantity;
      double value = 0.0;
      std::string message;

      bool stopped() const { return kind != StopKind::None; }
      void clear() { kind = StopKind::None; }
    };

    /// Projection helpers: x(rows) of a 6-vector, A(rows, rows) of a 6x6.
    template<typename Out>
    inline void taskVec(const TaskSpace & task, const Vector6d & x, Eigen::MatrixBase<Out> const & out)
    {
      Out & o = const_cast<Out &>(out.derived());
      for (int k = 0; k < task.dim(); ++k)
        o[k] = x[task.rows[static_cast<std::size_t>(k)]];
    }
    template<typename Out>
    inline void taskMat(const TaskSpace & task, const Matrix6d & A, Eigen::MatrixBase<Out> const & out)
    {
      Out & o = const_cast<Out &>(out.derived());
      const int k = task.dim();
      for (int j = 0; j < k; ++j)
        for (int i = 0; i < k; ++i)
          o(i, j) = A(task.rows[static_cast<std::size_t>(i)], task.rows[static_cast<std::size_t>(j)]);
    }

    /// ``u += P internal`` (the agent's prescribed internal wrench, when given), then
    /// ``tau = g_i(q) + J^T u``: what gravity compensation and the impedance law send to the
    /// joints (Python: gravity.py, impedance.py). Uses the law data's ``out.u``, ``tmp_k``,
    /// ``Jt``, ``tmp_tau`` and writes ``tau``.
    template<typename LawData>
    inline void gravityPlusTaskTorque(const AgentContext & ctx, AgentObservation & o, LawData & d)
    {
      const TaskSpace & P = ctx.arm.task;
      if (o.has_internal)
      {
        taskVec(P, o.internal, d.tmp_k);
        d.out.u += d.tmp_k;
      }
      d.tau = gravityTorque(ctx.arm, o.arm_data, o.q);
      P.rowsOf(o.J, d.Jt);
      d.tmp_tau.noalias() = d.Jt.transpose() * d.out.u;
      d.tau += d.tmp_tau;
    }

    /// Names of the task coordinates (TaskSpace.coordinate_names).
    const char * coordinateName(const TaskSpace & task, int k);

    /// printf into a std::string (stop messages only: allocates).
    std::string format(const char * fmt, ...);

    /// Fill a stop from a SingularConfigurationError thrown by the arm's task-space terms:
    /// quantity "cond(J)", value the 1-norm condition number of the task Jacobian J
    /// (inf when singular), message the exception's (Python's) message.
    void singularStop(ControllerStop & stop, double t, const std::exception & e, const MatrixXd & J);
  } // namespace control
} // namespace coopmanip
