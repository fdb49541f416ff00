// Block-wise solution of the closed chain (mirror of coopmanip/sim/blockwise.py).
//
// The plant's joint-space inertia is block-diagonal (every arm hangs from the world,
// the object is a free-flyer) and each weld couples one arm with the object only. So
// the constraint system that constraintDynamics factors as one sparse KKT matrix
//
//     M_i a_i = b_i + A_i^T f_i,   M_O a_O = b_O + sum_i B_i^T f_i,   A_i a_i + B_i a_O = r_i
//
// (b = tau - nle, f_i the weld force in the weld frame c1, r_i the weld acceleration
// target with Pinocchio's Baumgarte terms) is solved arm by arm: with
// D_i = A_i M_i^-1 A_i^T (6 x 6) and e_i = r_i - A_i M_i^-1 b_i,
//
//     (M_O + sum_i B_i^T D_i^-1 B_i) a_O = b_O + sum_i B_i^T D_i^-1 e_i
//     f_i = D_i^-1 (e_i - B_i a_O),   a_i = M_i^-1 (b_i + A_i^T f_i).
//
// Linear in the number of arms; the same equations, Baumgarte terms and sign
// conventions as Pinocchio's constraintDynamics (LOCAL CONTACT_6D), which the tests
// hold it against. The projection's J_c J_c^T = blockdiag(A_i A_i^T) + B B^T is
// inverted the same way (Woodbury on the object block).
#pragma once

#include "coopmanip/plant.hpp"

namespace coopmanip
{
  /// Whether the chain can be solved block-wise: spatial task (planar chains leave the
  /// welds' out-of-plane rows redundant) and every arm with at least 6 joints.
  bool blockwiseEligible(const PlantModel & plant);

  /// Constrained accelerations into data.pin_data.ddq and the weld forces into the
  /// active constraint datas' contact_force, as constraintDynamics leaves them.
  /// `tau` (nv) is the total generalized force (friction and the object's body wrench
  /// included). Returns false, with nothing written, when a block is not positive
  /// definite (an arm at a singularity): the caller falls back to constraintDynamics.
  bool blockwiseDynamics(
    const PlantModel & plant, PlantData & data, const VectorXd & q, const VectorXd & v,
    const VectorXd & tau);

  /// Gauss-Newton projection of q onto the welds, then of v onto J_c v = 0, in place:
  /// the same iteration, tolerance and ridge as projectToConstraints, block-wise.
  void blockwiseProjection(
    const PlantModel & plant, PlantData & data, VectorXd & q, VectorXd & v, double tol,
    int max_iter);
} // namespace coopmanip
