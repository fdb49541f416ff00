// Private: the Pinocchio 4.1 algorithms this core calls, declared exactly as Pinocchio
// declares them (include/pinocchio/algorithm/*.hpp and src/algorithm/*.hxx of the `pin`
// wheel), but without their inline definitions, plus the explicit-instantiation
// declarations of libpinocchio_default.so.
//
// Why: with PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION the headers do declare these
// instantiations `extern`, but they are inline templates, and GCC still instantiates
// (and at -O2 inlines) their whole bodies when it sees the definition. Measured on
// this machine: one call of constraintDynamics costs ~35 s of compile time and 2 GB,
// for code that already sits in the wheel's library. Declaring them here, and never
// including the algorithm headers in the same translation unit, makes every call
// below an ordinary call into libpinocchio_default.so: the same machine code the
// Python bindings run, and a build that fits the 2-core budget.
//
// The declarations drop Pinocchio's `inline` (which only asks for a definition in
// every unit that calls it; here the definition is the library's). Mangled names do
// not depend on it. Every call site must pass exactly these argument types (VectorXd, Matrix6x,
// Eigen::Ref<const VectorXd> where the wheel instantiated that); anything else fails
// at link time, never silently. The names must stay in step with the wheel: the
// exact `pin` version is checked at import.
#pragma once

#include <vector>

#include <pinocchio/multibody.hpp>
#include <pinocchio/constraints.hpp>
#include <pinocchio/algorithm/proximal.hpp>

namespace pinocchio
{
  namespace coopmanip_decl
  {
    typedef Eigen::Ref<const context::VectorXs> RefC;
  } // namespace coopmanip_decl

  // --- frames.hpp ------------------------------------------------------------------
  template<typename Scalar, int Options, template<typename, int> class JointCollectionTpl>
  void updateFramePlacements(
    const ModelTpl<Scalar, Options, JointCollectionTpl> & model,
    DataTpl<Scalar, Options, JointCollectionTpl> & data);

  template<
    typename Scalar,
    int Options,
    template<typename, int> class JointCollectionTpl,
    typename ConfigVectorType>
  void framesForwardKinematics(
    const ModelTpl<Scalar, Options, JointCollectionTpl> & model,
    DataTpl<Scalar, Options, JointCollectionTpl> & data,
    const Eigen::MatrixBase<ConfigVectorType> & q);

  template<
    typename Scalar,
    int Options,
    template<typename, int> class JointCollectionTpl,
    typename ConfigVectorType,
    typename Matrix6xLike>
  void computeFrameJacobian(
    const ModelTpl<Scalar, Options, JointCollectionTpl> & model,
    DataTpl<Scalar, Options, JointCollectionTpl> & data,
    const Eigen::MatrixBase<ConfigVectorType> & q,
    const FrameIndex frame_id,
    const ReferenceFrame reference_frame,
    const Eigen::MatrixBase<Matrix6xLike> & J);

  template<
    typename Scalar,
    int Options,
    template<typename, int> class JointCollectionTpl,
    typename Matrix6xLike>
  void getFrameJacobianTimeVariation(
    const ModelTpl<Scalar, Options, JointCollectionTpl> & model,
    DataTpl<Scalar, Options, JointCollectionTpl> & data,
    const FrameIndex frame_id,
    const ReferenceFrame rf,
    const Eigen::MatrixBase<Matrix6xLike> & dJ);

  // --- crba.hpp --------------------------------------------------------------------
  template<
    typename Scalar,
    int Options,
    template<typename, int> class JointCollectionTpl,
    typename ConfigVectorType>
  const typename DataTpl<Scalar, Options, JointCollectionTpl>::MatrixXs & crba(
    const ModelTpl<Scalar, Options, JointCollectionTpl> & model,
    DataTpl<Scalar, Options, JointCollectionTpl> & data,
    const Eigen::MatrixBase<ConfigVectorType> & q,
    const Convention convention);

  // --- regressor.hpp ---------------------------------------------------------------
  template<
    typename Scalar,
    int Options,
    template<typename, int> class JointCollectionTpl,
    typename ConfigVectorType,
    typename TangentVectorType1,
    typename TangentVectorType2>
  typename DataTpl<Scalar, Options, JointCollectionTpl>::MatrixXs & computeJointTorqueRegressor(
    const ModelTpl<Scalar, Options, JointCollectionTpl> & model,
    DataTpl<Scalar, Options, JointCollectionTpl> & data,
    const Eigen::MatrixBase<ConfigVectorType> & q,
    const Eigen::MatrixBase<TangentVectorType1> & v,
    const Eigen::MatrixBase<TangentVectorType2> & a);

  // --- constrained-dynamics.hpp ----------------------------------------------------
  template<
    typename Scalar,
    int Options,
    template<typename, int> class JointCollectionTpl,
    class ConstraintModel,
    class ConstraintModelAllocator,
    class ConstraintData,
    class ConstraintDataAllocator>
  void initConstraintDynamics(
    const ModelTpl<Scalar, Options, JointCollectionTpl> & model,
    DataTpl<Scalar, Options, JointCollectionTpl> & data,
    const std::vector<ConstraintModel, ConstraintModelAllocator> & contact_models,
    const std::vector<ConstraintData, ConstraintDataAllocator> & contact_datas);

  template<
    typename Scalar,
    int Options,
    template<typename, int> class JointCollectionTpl,
    typename ConfigVectorType,
    typename TangentVectorType1,
    typename TangentVectorType2,
    class ConstraintModelAllocator,
    class ConstraintDataAllocator>
  const typename DataTpl<Scalar, Options, JointCollectionTpl>::TangentVectorType &
  constraintDynamics(
    const ModelTpl<Scalar, Options, JointCollectionTpl> & model,
    DataTpl<Scalar, Options, JointCollectionTpl> & data,
    const Eigen::MatrixBase<ConfigVectorType> & q,
    const Eigen::MatrixBase<TangentVectorType1> & v,
    const Eigen::MatrixBase<TangentVectorType2> & tau,
    const std::vector<RigidConstraintModelTpl<Scalar, Options>, ConstraintModelAllocator> &
      contact_models,
    std::vector<RigidConstraintDataTpl<Scalar, Options>, ConstraintDataAllocator> & contact_datas,
    ProximalSettingsTpl<Scalar> & settings);

  // --- the impl:: kernels behind the make_const_ref wrappers (rnea, jacobian, kinematics)
  namespace impl
  {
    template<
      typename Scalar,
      int Options,
      template<typename, int> class JointCollectionTpl,
      typename ConfigVectorType>
    const typename DataTpl<Scalar, Options, JointCollectionTpl>::TangentVectorType &
    computeGeneralizedGravity(
      const ModelTpl<Scalar, Options, JointCollectionTpl> & model,
      DataTpl<Scalar, Options, JointCollectionTpl> & data,
      const Eigen::MatrixBase<ConfigVectorType> & q);

    template<
      typename Scalar,
      int Options,
      template<typename, int> class JointCollectionTpl,
      typename ConfigVectorType,
      typename TangentVectorType>
    const typename DataTpl<Scalar, Options, JointCollectionTpl>::MatrixXs & computeCoriolisMatrix(
      const ModelTpl<Scalar, Options, JointCollectionTpl> & model,
      DataTpl<Scalar, Options, JointCollectionTpl> & data,
      const Eigen::MatrixBase<ConfigVectorType> & q,
      const Eigen::MatrixBase<TangentVectorType> & v);

    template<
      typename Scalar,
      int Options,
      template<typename, int> class JointCollectionTpl,
      typename ConfigVectorType>
    const typename DataTpl<Scalar, Options, JointCollectionTpl>::Matrix6x & computeJointJacobians(
      const ModelTpl<Scalar, Options, JointCollectionTpl> & model,
      DataTpl<Scalar, Options, JointCollectionTpl> & data,
      const Eigen::MatrixBase<ConfigVectorType> & q);

    template<
      typename Scalar,
      int Options,
      template<typename, int> class JointCollectionTpl,
      typename ConfigVectorType,
      typename TangentVectorType>
    const typename DataTpl<Scalar, Options, JointCollectionTpl>::Matrix6x &
    computeJointJacobiansTimeVariation(
      const ModelTpl<Scalar, Options, JointCollectionTpl> & model,
      DataTpl<Scalar, Options, JointCollectionTpl> & data,
      const Eigen::MatrixBase<ConfigVectorType> & q,
      const Eigen::MatrixBase<TangentVectorType> & v);

    template<
      typename Scalar,
      int Options,
      template<typename, int> class JointCollectionTpl,
      typename ConfigVectorType,
      typename TangentVectorType>
    const typename DataTpl<Scalar, Options, JointCollectionTpl>::TangentVectorType &
    nonLinearEffects(
      const ModelTpl<Scalar, Options, JointCollectionTpl> & model,
      DataTpl<Scalar, Options, JointCollectionTpl> & data,
      const Eigen::MatrixBase<ConfigVectorType> & q,
      const Eigen::MatrixBase<TangentVectorType> & v);

    template<
      typename Scalar,
      int Options,
      template<typename, int> class JointCollectionTpl,
      typename ConfigVectorType>
    void forwardKinematics(
      const ModelTpl<Scalar, Options, JointCollectionTpl> & model,
      DataTpl<Scalar, Options, JointCollectionTpl> & data,
      const Eigen::MatrixBase<ConfigVectorType> & q);
  } // namespace impl

  // --- the instantiations libpinocchio_default.so exports -----------------------------
  using coopmanip_decl::RefC;

  extern template void updateFramePlacements<context::Scalar, context::Options, JointCollectionDefaultTpl>(
    const Model &, Data &);
  extern template void framesForwardKinematics<
    context::Scalar, context::Options, JointCollectionDefaultTpl, context::VectorXs>(
    const Model &, Data &, const Eigen::MatrixBase<context::VectorXs> &);
  extern template void computeFrameJacobian<
    context::Scalar, context::Options, JointCollectionDefaultTpl, context::VectorXs, context::Matrix6xs>(
    const Model &, Data &, const Eigen::MatrixBase<context::VectorXs> &, const FrameIndex,
    const ReferenceFrame, const Eigen::MatrixBase<context::Matrix6xs> &);
  extern template void getFrameJacobianTimeVariation<
    context::Scalar, context::Options, JointCollectionDefaultTpl, context::Matrix6xs>(
    const Model &, Data &, const FrameIndex, const ReferenceFrame,
    const Eigen::MatrixBase<context::Matrix6xs> &);
  extern template const context::MatrixXs &
  crba<context::Scalar, context::Options, JointCollectionDefaultTpl, RefC>(
    const Model &, Data &, const Eigen::MatrixBase<RefC> &, const Convention);
  extern template context::MatrixXs & computeJointTorqueRegressor<
    context::Scalar, context::Options, JointCollectionDefaultTpl, context::VectorXs,
    context::VectorXs, context::VectorXs>(
    const Model &, Data &, const Eigen::MatrixBase<context::VectorXs> &,
    const Eigen::MatrixBase<context::VectorXs> &, const Eigen::MatrixBase<context::VectorXs> &);
  extern template void initConstraintDynamics<
    context::Scalar, context::Options, JointCollectionDefaultTpl, RigidConstraintModel,
    typename RigidConstraintModelVector::allocator_type, RigidConstraintData,
    typename RigidConstraintDataVector::allocator_type>(
    const Model &, Data &, const RigidConstraintModelVector &, const RigidConstraintDataVector &);
  extern template const context::VectorXs & constraintDynamics<
    context::Scalar, context::Options, JointCollectionDefaultTpl, context::VectorXs,
    context::VectorXs, context::VectorXs, typename RigidConstraintModelVector::allocator_type,
    typename RigidConstraintDataVector::allocator_type>(
    const Model &, Data &, const Eigen::MatrixBase<context::VectorXs> &,
    const Eigen::MatrixBase<context::VectorXs> &, const Eigen::MatrixBase<context::VectorXs> &,
    const RigidConstraintModelVector &, RigidConstraintDataVector &,
    ProximalSettingsTpl<context::Scalar> &);

  namespace impl
  {
    extern template const context::VectorXs &
    computeGeneralizedGravity<context::Scalar, context::Options, JointCollectionDefaultTpl, RefC>(
      const Model &, Data &, const Eigen::MatrixBase<RefC> &);
    extern template const context::MatrixXs &
    computeCoriolisMatrix<context::Scalar, context::Options, JointCollectionDefaultTpl, RefC, RefC>(
      const Model &, Data &, const Eigen::MatrixBase<RefC> &, const Eigen::MatrixBase<RefC> &);
    extern template const context::Matrix6xs &
    computeJointJacobians<context::Scalar, context::Options, JointCollectionDefaultTpl, RefC>(
      const Model &, Data &, const Eigen::MatrixBase<RefC> &);
    extern template const context::Matrix6xs & computeJointJacobiansTimeVariation<
      context::Scalar, context::Options, JointCollectionDefaultTpl, RefC, RefC>(
      const Model &, Data &, const Eigen::MatrixBase<RefC> &, const Eigen::MatrixBase<RefC> &);
    extern template const context::VectorXs &
    nonLinearEffects<context::Scalar, context::Options, JointCollectionDefaultTpl, RefC, RefC>(
      const Model &, Data &, const Eigen::MatrixBase<RefC> &, const Eigen::MatrixBase<RefC> &);
    extern template void
    forwardKinematics<context::Scalar, context::Options, JointCollectionDefaultTpl, RefC>(
      const Model &, Data &, const Eigen::MatrixBase<RefC> &);
  } // namespace impl
} // namespace pinocchio
