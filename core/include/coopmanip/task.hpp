// Task spaces: which rows of a world twist [v; omega] a scenario controls
// (mirror of coopmanip/models/task.py).
#pragma once

#include <vector>

#include "coopmanip/fwd.hpp"

namespace coopmanip
{
  /// Selected rows `rows` (indices into 0..5) of a [linear; angular] 6-vector.
  struct TaskSpace
  {
    std::string name;
    std::vector<int> rows;

    TaskSpace() = default;
    TaskSpace(std::string name, std::vector<int> rows);

    int dim() const { return static_cast<int>(rows.size()); }
    bool isSpatial() const { return dim() == 6; }

    /// `P A` for a 6 x n matrix (e.g. a Jacobian): out (dim x n) = A(rows, :).
    template<typename Matrix6Like, typename OutLike>
    void rowsOf(const Eigen::MatrixBase<Matrix6Like> & A, const Eigen::MatrixBase<OutLike> & out) const
    {
      OutLike & o = out.const_cast_derived();
      for (int k = 0; k < dim(); ++k)
        o.row(k) = A.row(rows[static_cast<std::size_t>(k)]);
    }
  };

  /// The two task spaces of coopmanip (SPATIAL, PLANAR_XZ_PITCH).
  TaskSpace spatialTask();
  TaskSpace planarXZPitchTask();
} // namespace coopmanip
