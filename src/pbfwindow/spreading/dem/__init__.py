"""DEM engine for powder spreading (stage 1): Hertz-Mindlin + JKR + rolling friction.

Public API: SpreadCase, spread, prepare_pile, SpreadResult, Dem (the engine),
Walls, load_dem, pair_table, fit_psd.
"""

from .case import SpreadCase
from .engine import BlowUpError, Dem, Walls
from .params import load_dem, pair_table, rayleigh_time_step
from .psd import fit_psd, volume_quantiles
from .spread import SpreadResult, build_setup, check_cost, prepare_pile, spread

__all__ = ["SpreadCase", "spread", "prepare_pile", "SpreadResult", "Dem", "Walls", "BlowUpError",
           "load_dem", "pair_table", "rayleigh_time_step", "fit_psd", "volume_quantiles",
           "build_setup", "check_cost"]
