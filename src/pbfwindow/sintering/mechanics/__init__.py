"""Thermo-mechanics of the sintered track: thermal stress and distortion (METHOD 3.1).

Sequentially coupled to the thermal model: the temperature history on the same
hexahedral mesh drives a quasi-static linear thermo-elastic solve with element
birth (powder and melt are soft; material that solidified after melting bears
stress from its solidification temperature on).
"""

from .elastic import ElasticProperties  # noqa: F401
from .solver import (  # noqa: F401
                     BOUNDARIES,
                     ElasticSystem,
                     MechanicalState,
                     boundary_dofs,
                     solve_history,
                     summary,
                     von_mises,
)
