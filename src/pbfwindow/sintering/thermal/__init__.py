"""Stage 2: transient 3D heat conduction of the moving laser in the powder bed.

Trilinear hexahedral elements on a graded tensor-product mesh, lumped heat
capacity, explicit enthalpy time stepping with automatic step control, and the
Gaussian + Beer-Lambert source integrated exactly in time along the scan path.
"""

from .mesh import Mesh, build_mesh, graded_axis, MESH_PRESETS  # noqa: F401
from .source import Beam, ScanPath, Segment, single_track, hatched_tracks, contour_pass  # noqa: F401
from .properties import BedProperties  # noqa: F401
from .bed import BedField  # noqa: F401
from .solver import ThermalResult, simulate  # noqa: F401
