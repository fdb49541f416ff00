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
// Parameters, outputs and state: coopmanip/control/law_params.hpp (generated from the
// Python declaration, coopmanip.control.adaptive.SCHEMA).
#pragma once

#include "coopmanip/control/law_params.hpp"
#include "coopmanip/control/regressor.hpp"

namespace coopmanip
{
  namespace control
  {
    /// Agent controller description (Python: AdaptiveController's immutable part): the
    /// context and the parameters (gains, the estimates' start, the paper's disturbance
    /// structure delta_paper = [omega_i, phase_i, omega_O, phase_O], the projection boxes).
    struct AdaptiveController
    {
      AgentContext ctx;
      AdaptiveControllerParams params;
      bool has_projection = false;  ///< all four projection bounds given

      /// Refuses redundant arms, a context without a desired trajectory and parameters of
      /// the wrong sizes (std::invalid_argument, as the Python constructor's InputError).
      AdaptiveController(AgentContext ctx, AdaptiveControllerParams params);

      AdaptiveControllerData createData() const;
    };

    /// State and scratch of one adaptive agent. The public outputs are the Python
    /// ControlOutput: tau and the internals (same names and sizes).
    struct AdaptiveControllerData
    {
      explicit AdaptiveControllerData(const AdaptiveController & c);

      AgentObservation obs;
      TaskRegressorData regressor;  ///< Y_i (the fused Slotine-Li task regressor)
      // state: the estimates, and the rates of the last step (integrated at the next one)
      AdaptiveControllerState state, rate;
      QuaternionTrack zO, zd;
      bool has_pending = false;
      double pending_t = 0.0;
      // outputs
      VectorXd tau;  ///< nv
      AdaptiveControllerOutputs out;
      ControllerStop stop;
      // scratch
      Vector6d e6, v_f, vd_f, tmp6, tmp6b;
      VectorXd v_ri, a_ri, bracket, w, delta_i, delta_O, tmp_k, tmp_k2, Ytheta, Jiw;
      Matrix6x10d Y_O6;
      MatrixXd Y_O, J_M, J_Oi, Jt;
    };

    /// The projection boxes on the estimates (np.clip), when the law has them.
    void projectState(const AdaptiveController & c, AdaptiveControllerData & d);

    /// The integrator set the estimates (set_law_state / rate): no Euler step pending;
    /// `project`: inside the boxes.
    void stateSet(const AdaptiveController & c, AdaptiveControllerData & d, bool project);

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
