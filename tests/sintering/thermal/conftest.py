import pytest

from pbfwindow.materials import load_material
from pbfwindow.sintering.thermal import BedProperties


@pytest.fixture(scope="session")
def peek():
    return load_material("peek")


@pytest.fixture(scope="session")
def constant_props(peek):
    """Constant properties, no consolidation, no surface losses: the analytic case."""
    th = peek.thermal.model_copy(update={"melt_onset_C": 5000.0, "melt_end_C": 5001.0,
                                         "decomposition_C": 6000.0, "emissivity": 0.0,
                                         "convection_W_m2K": 0.0, "conductivity_W_mK": 2.0})
    return BedProperties.from_material(peek.model_copy(update={"thermal": th}))
