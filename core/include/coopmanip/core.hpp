// The whole C++ API of coopmanip-core.
#pragma once

#include "coopmanip/fwd.hpp"
#include "coopmanip/task.hpp"
#include "coopmanip/arm.hpp"
#include "coopmanip/plant.hpp"
#include "coopmanip/disturbances.hpp"
#include "coopmanip/integrate.hpp"
#include "coopmanip/serialization.hpp"
