// The four agent control laws of coopmanip-core (mirror of coopmanip/control/).
#pragma once

#include "coopmanip/control/common.hpp"
#include "coopmanip/control/regressor.hpp"
#include "coopmanip/control/adaptive.hpp"
#include "coopmanip/control/ppc.hpp"
#include "coopmanip/control/computed_torque.hpp"
#include "coopmanip/control/gravity.hpp"
