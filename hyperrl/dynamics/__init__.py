"""Pure-torch physics: the forced KS equation and the double-gyre flow. Knows nothing of RL."""

from __future__ import annotations

from hyperrl.dynamics.gyre import DOMAIN, double_gyre_velocity, ftle_field, gyre_step
from hyperrl.dynamics.ks import KSSolver

__all__ = ["KSSolver", "double_gyre_velocity", "gyre_step", "ftle_field", "DOMAIN"]
