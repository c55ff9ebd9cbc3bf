"""pbfwindow: the process window of polymer laser powder bed fusion, by simulation.

Stage 1 spreads a powder layer with a DEM roller model; stage 2 scans it with a
moving-laser thermal FEM model; the window logic turns melt pools into laser
parameters.  SI units inside; units in names at the edges (CSV/JSON/CLI).
"""

__version__ = "0.1.0"

from .errors import InputError  # noqa: F401
from .materials import Material, load_material, list_materials  # noqa: F401
