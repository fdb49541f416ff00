// Boost.Serialization of pinocchio::Model, alone in this translation unit: the archive
// code is slow to compile and nothing else needs it.
#include "coopmanip/serialization.hpp"

#include <pinocchio/serialization.hpp>

namespace coopmanip
{
  pinocchio::Model modelFromString(const std::string & str)
  {
    pinocchio::Model model;
    try
    {
      model.loadFromString(str);
    }
    catch (const std::exception & e)
    {
      throw std::invalid_argument(
        std::string("modelFromString: not a pinocchio.Model.saveToString() archive (") + e.what()
        + ")");
    }
    return model;
  }
} // namespace coopmanip
