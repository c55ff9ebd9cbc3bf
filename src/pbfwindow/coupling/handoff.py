"""The hand-off of a spread layer to the sintering stage, relative to the calibration's state.

The optics of stage 2 were calibrated on a bed of porosity phi_ref (the real powder,
PEEK: 1 - rho_tap / rho_solid = 0.680).  A DEM layer's own density is not the same
thing: spheres pack denser than the real powder, so handing stage 2 the layer's raw
porosity mixes two reference states.  Stage 2 receives the layer relative to the
state its calibration was made in:

    porosity_eff = 1 - (rho_layer / rho_ref) (1 - phi_ref)

rho_ref: the density that stage 1 gives for the calibration's bed, i.e. the simulated
bulk density of the DEM powder (rho_bulk,DEM, spreading.bulk_density; the study passes
it).  Without it the tap density of METHOD 1.3 stands in (porosity_eff is then the
layer's own porosity), and the record says so.  A layer at exactly rho_ref gets
phi_ref, i.e. the calibrated bed; a denser layer gets a lower porosity (more mass to
heat, and more extinction per unit depth).

rho_bulk,DEM is a poured density and phi_ref a tap-density porosity: the real powder's
poured density lies below its tap density by its Hausner ratio (not published), so a
layer's porosity_eff taken against rho_bulk,DEM is, if anything, too low.

The mapped-layer path (docs/mapping.md) uses the same reference: every element's
solid fraction is scaled by `solid_fraction_scale` = (1 - phi_ref) rho_solid / rho_ref,
so the mapped field's mean is 1 - porosity_eff.
"""

from __future__ import annotations

from ..errors import InputError, require_positive
from ..materials import Material
from ..schema import Number, Record

TAP_DENSITY_SOURCE = ("tap density of the powder (METHOD 1.3), standing in for the simulated bulk density "
                      "of the DEM powder, which this run does not have")


def reference_porosity(material: Material) -> float:
    """phi_ref: the porosity the material's optics were calibrated at (the tap-density porosity
    when the calibration does not record one)."""
    o = material.optics
    return o.reference_porosity if (o is not None and o.reference_porosity is not None) else material.porosity


def effective_porosity(layer_density_kg_m3: float, reference_density_kg_m3: float,
                       reference_porosity: float) -> float:
    """porosity_eff = 1 - (rho_layer / rho_ref) (1 - phi_ref) (see the module doc)."""
    rho = require_positive("layer density (kg/m3)", layer_density_kg_m3)
    rho_ref = require_positive("reference density (kg/m3)", reference_density_kg_m3)
    phi_ref = float(reference_porosity)
    if not 0.0 <= phi_ref < 1.0:
        raise InputError("reference porosity", phi_ref, "must lie in [0, 1)")
    p = 1.0 - rho / rho_ref * (1.0 - phi_ref)
    if not 0.0 <= p < 1.0:
        raise InputError("effective porosity", p, f"must lie in [0, 1): the layer ({rho:.4g} kg/m3) is too dense "
                         f"for the reference ({rho_ref:.4g} kg/m3 at porosity {phi_ref:.3f})")
    return p


class HandOff(Record):
    """How a layer was handed to stage 2: its density, the reference it was taken against
    and the porosity stage 2 ran at."""

    layer_density_kg_m3: Number(gt=0)
    layer_porosity: Number(ge=0, lt=1)             # the layer's own: 1 - rho_layer / rho_solid
    reference_density_kg_m3: Number(gt=0)
    reference_density_source: str
    reference_porosity: Number(ge=0, lt=1)         # phi_ref of the calibration
    effective_porosity: Number(ge=0, lt=1)
    solid_fraction_scale: Number(gt=0)             # applied to a mapped layer's solid fraction


def hand_off(material: Material, layer_density_kg_m3: float, reference_density_kg_m3: float | None = None,
             reference_density_source: str | None = None) -> HandOff:
    """The hand-off of a layer of this density; reference_density_kg_m3 None: the tap density
    (see the module doc)."""
    if reference_density_kg_m3 is None:
        rho_ref, source = material.powder.tap_density_kg_m3, TAP_DENSITY_SOURCE
    else:
        rho_ref = float(reference_density_kg_m3)
        source = reference_density_source or "given reference density"
    phi_ref = reference_porosity(material)
    rho_s = material.solid.density_kg_m3
    return HandOff(layer_density_kg_m3=layer_density_kg_m3, layer_porosity=1.0 - layer_density_kg_m3 / rho_s,
                   reference_density_kg_m3=rho_ref, reference_density_source=source, reference_porosity=phi_ref,
                   effective_porosity=effective_porosity(layer_density_kg_m3, rho_ref, phi_ref),
                   solid_fraction_scale=(1.0 - phi_ref) * rho_s / rho_ref)
