// Models handed over from Python as pinocchio.Model.saveToString() (Boost.Serialization
// text archive), so that the C++ side runs exactly the model the Python side built.
// Defined in its own translation unit (src/serialization.cpp): it is slow to compile.
#pragma once

#include <string>

#include "coopmanip/fwd.hpp"

namespace coopmanip
{
  /// The model saved by pinocchio.Model.saveToString() (or Model::saveToString).
  pinocchio::Model modelFromString(const std::string & str);
} // namespace coopmanip
