// coopmanip C++ core: common types.
//
// The C++ mirror of coopmanip's Python reference (src/coopmanip/models/arm.py,
// models/task.py, sim/plant.py, sim/integrate.py, sim/disturbances.py). Pinocchio's
// habits: an immutable Model, a scratch Data preallocated once, stateless functions
// of (model, data, q, v, ...) that return references into data. Arguments are
// Eigen::VectorXd so that every Pinocchio call links to the explicit instantiations
// of the `pin` wheel's libpinocchio_default.so instead of being compiled here.
#pragma once

#include <stdexcept>
#include <string>

#include <Eigen/Core>

#include <pinocchio/multibody.hpp>

namespace coopmanip
{
  typedef Eigen::VectorXd VectorXd;
  typedef Eigen::MatrixXd MatrixXd;
  typedef Eigen::Matrix<double, 6, Eigen::Dynamic> Matrix6Xd;
  typedef Eigen::Matrix<double, 6, 1> Vector6d;
  typedef Eigen::Vector3d Vector3d;
  typedef Eigen::Matrix3d Matrix3d;
  /// (N, 6) stacks of wrenches, one row per agent, laid out like numpy's (N, 6).
  typedef Eigen::Matrix<double, Eigen::Dynamic, 6, Eigen::RowMajor> WrenchStack;
  typedef pinocchio::SE3 SE3;

  /// Task-space terms asked for where the task Jacobian is (nearly) singular, or of a
  /// redundant arm (Python: coopmanip.models.arm.SingularConfigurationError, a ValueError).
  class SingularConfigurationError : public std::invalid_argument
  {
  public:
    explicit SingularConfigurationError(const std::string & what)
    : std::invalid_argument(what)
    {
    }
  };

  /// Non-finite plant state after a step (Python: FloatingPointError).
  class NonFiniteStateError : public std::runtime_error
  {
  public:
    explicit NonFiniteStateError(const std::string & what)
    : std::runtime_error(what)
    {
    }
  };

  /// A factorization that failed (Python: numpy.linalg.LinAlgError).
  class LinAlgError : public std::runtime_error
  {
  public:
    explicit LinAlgError(const std::string & what)
    : std::runtime_error(what)
    {
    }
  };
} // namespace coopmanip
