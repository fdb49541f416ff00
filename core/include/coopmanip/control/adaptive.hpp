// The paper's adaptive controller with quaternion feedback, per agent (mirror of
// coopmanip/control/adaptive.py; the module docstring there has the law and errata).
//
//   e_p = p_O - p_d,  e_zeta = zeta_d (x) zeta_O^+,  s = e_eps or e_phi e_eps
//   v_f = [pdot_d - k_p e_p; omega_d + k_zeta s],  e_vf = v_O - v_f
//   u_i = Y_i theta_i^ + delta_i d_i^ + J_Mi [-e + Y_O theta_O^ + delta_O d_O^ - K_v e_vf]
//   tau_i = J_i^T u_i
//
// with explicit-Euler adaptation at the control instants (the derivatives of step k are
// applied at the start of step k+1, with h = t_k+1 - t_k). Square arms only.
#pragma once

#include "coopmanip/control/common.hpp"
#include "coopmanip/control/regressor.hpp"
#include "coopmanip/disturbances.hpp"

namespace coopmanip
{
  namespace control
  {
    /// The paper's known disturbance structure (PaperDelta), rad/s and rad.
    struct PaperDelta
    {
      double omega_i, phase_i, omega_O, phase_O;
      ObjectNorm object_norm = ObjectNorm::Pose;
    };

    enum class AdaptiveError
    {
      Quaternion,     ///< s = e_eps (main text)
      UnwindingFree,  ///< s = e_phi e_eps (Remark "Unwinding")
    };

    enum class QuaternionSign
    {
      Nearest,    ///< zeta_O starts on the sign nearest zeta_d (e_phi >= 0)
      Canonical,  ///< zeta_O starts with w >= 0
    };

    /// AdaptiveGains, with the scalars already broadcast (k_p, k_zeta: 3; K_v: task dim).
    struct AdaptiveGains
    {
      Vector3d k_p = Vector3d::Ones(), k_zeta = Vector3d::Ones();
      VectorXd K_v;
      double gamma_i = 1.0, gamma_O = 1.0, beta_i = 1.0, beta_O = 1.0;
      AdaptiveError error = AdaptiveError::Quaternion;
      bool has_delta = false;  ///< delta = PaperDelta (user delta functions are not supported)
      PaperDelta delta{0.0, 0.0, 0.0, 0.0, ObjectNorm::Pose};
      bool has_projection = false;  ///< boxes theta_i^ in [lo_i, hi_i], theta_O^ in [lo_O, hi_O]
      VectorXd lo_i, hi_i, lo_O, hi_O;
      QuaternionSign quaternion_sign = QuaternionSign::Nearest;
    };

    struct AdaptiveControllerData;

    /// Agent controller description (Python: AdaptiveController's immutable part).
    struct AdaptiveController
    {
      AgentContext ctx;
      AdaptiveGains gains;
      VectorXd theta_i0;                       ///< initial theta_i^ (arm nparams)
      Eigen::Matrix<double, 10, 1> theta_O0;   ///< initial theta_O^

      /// Refuses redundant arms, a context without a desired trajectory and gains of the
      /// wrong sizes (std::invalid_argument, as the Python constructor's InputError).
      AdaptiveController(AgentContext ctx, AdaptiveGains gains, VectorXd theta_i0,
                         const Eigen::Matrix<double, 10, 1> & theta_O0);

      AdaptiveControllerData createData() const;
    };

    /// State and scratch of one adaptive agent. The public outputs are the Python
    /// ControlOutput: tau and the internals (same names and sizes).
    struct AdaptiveControllerData
    {
      explicit AdaptiveControllerData(const AdaptiveController & c);

      AgentObservation obs;
      TaskRegressorData regressor;  ///< Y_i (the fused Slotine-Li task regressor)
      // state
      VectorXd theta_i;
      Eigen::Matrix<double, 10, 1> theta_O;
      VectorXd d_i, d_O;          ///< size k with a delta, else 0
      QuaternionTrack zO, zd;
      bool has_pending = false;   ///< derivatives of the last step, integrated at the next one
      double pending_t = 0.0;
      VectorXd dtheta_i, dd_i, dd_O;
      Eigen::Matrix<double, 10, 1> dtheta_O;
      // outputs
      VectorXd tau;               ///< nv
      Vector3d e_p;
      Vector4d e_zeta;
      VectorXd e_vf, u;           ///< k
      VectorXd theta_hat;         ///< copy of theta_i at the step (nparams)
      Eigen::Matrix<double, 10, 1> theta_O_hat;
      VectorXd d_hat, d_O_hat;
      ControllerStop stop;
      // scratch
      Vector6d e6, v_f, vd_f, tmp6, tmp6b;
      VectorXd v_ri, a_ri, bracket, w, delta_i, delta_O, tmp_k, tmp_k2, Ytheta, Jiw;
      Matrix6x10d Y_O6;
      MatrixXd Y_O, J_M, J_Oi, Jt;
    };

    /// Reset the estimates to their initial values and restart the quaternion tracks
    /// (AdaptiveController.initialize). Never stops; returns true.
    bool initialize(const AdaptiveController & c, AdaptiveControllerData & d, double t0,
                    const Eigen::Ref<const VectorXd> & q0, const Eigen::Ref<const VectorXd> & dq0);

    /// One control instant (AdaptiveController.__call__): outputs in d. Returns false on a
    /// stop (a singular configuration; d.stop says which). Throws std::out_of_range for a
    /// t off the desired table's grid.
    bool step(const AdaptiveController & c, AdaptiveControllerData & d, double t,
              const Eigen::Ref<const VectorXd> & q, const Eigen::Ref<const VectorXd> & dq);
  } // namespace control
} // namespace coopmanip
