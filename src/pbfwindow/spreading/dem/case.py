"""The spreading case: every input of one DEM spreading run, validated, with defaults.

Defaults are the DEM benchmark case (benchmarks/bench_dem.py; METHOD 2.1 leaves L, w and D open):
bed 3 mm x 0.5 mm (w ~ 10.7 D50), roller 5 mm, gap 0.13 mm, 0.2 m/s, 5 rad/s,
3000 pile particles.  Load from TOML with `SpreadCase.from_toml(path)`; every
key is a field name below.
"""

from __future__ import annotations

from typing import Literal, Optional

from pydantic import BaseModel, Field, ValidationError, model_serializer, model_validator

from ...errors import from_validation
from ...io import read_toml
from ...schema import FINITE_INPUT, LayerThickness, Number
from .engine import SKIN_FRACTION
from .law import ContactLaw
from .params import PairScales


#: the roller's bounds (a recoater spreads at cm/s to a few m/s)
SPEED_MAX_M_S = 10.0
OMEGA_MAX_RAD_S = 1e4


class SpreadCase(BaseModel):
    model_config = FINITE_INPUT

    material: str = "peek"
    layer_thickness_m: LayerThickness() = 0.13e-3
    speed_m_s: Number(gt=0, le=SPEED_MAX_M_S) = 0.2
    omega_rad_s: Number(ge=0, le=OMEGA_MAX_RAD_S) = 5.0
    roller_diameter_m: Number(gt=0, le=0.2) = 5e-3
    bed_length_m: Number(gt=0, le=0.2) = 3e-3
    bed_width_m: Number(gt=0, le=0.05) = 0.5e-3
    particles: int = Field(3000, ge=1, le=5_000_000)   # pile particles of the sphere species
    powder_mass_kg: Number(gt=0, le=1.0, optional=True) = None  # overrides `particles` if set
    # powder dose / layer volume at tap density (overrides `particles`): the pile
    # grows with t x travel x width, as a machine's dosing does
    dose_factor: Number(gt=0, le=20, optional=True) = None
    seed: int = Field(0, ge=0, le=2**32 - 1)
    base: Literal["particles", "wall"] = "particles"
    base_thickness_m: Number(gt=0, le=5e-3) = 0.06e-3    # fixed particle base height (z <= this)
    time_step_s: Number(gt=0, le=1e-3, optional=True) = None   # None: Rayleigh x safety
    time_step_safety: Number(gt=0, le=1.0) = 0.2
    max_steps: Optional[int] = Field(None, ge=1)
    shear_modulus_Pa: Number(gt=0, le=1e12, optional=True) = None  # overrides the material's [dem]
    psd_truncation: tuple[Number(), Number()] = (0.01, 0.99)   # volume quantiles of the cut
    fibre_coarse_grain: Number(ge=1.0, le=10.0) = 1.0
    # the contact law, a sub-model per slot by name (law.registry); a case's `[contact]` table
    contact: ContactLaw = ContactLaw()
    # multipliers on the particle-particle pair coefficients (a powder calibration:
    # spreading.powder_calibration.apply_powder_calibration); left out of the dump while all 1,
    # so the cases (and their hashes) of the material's own powder are as before
    pair_scales: PairScales = PairScales()
    settle_time_s: Number(ge=0, le=1.0) = 1.0e-3
    final_settle_time_s: Number(ge=0, le=1.0) = 0.3e-3
    spread_distance_m: Number(gt=0, le=0.2, optional=True) = None  # roller axis travel; None = bed length
    snapshots: int = Field(10, ge=0, le=10000)             # VTU snapshots during spreading
    checkpoint_interval_steps: int = Field(50_000, ge=100)
    # Verlet skin / smallest radius (engine.SKIN_FRACTION by default: the one skin rule)
    skin_fraction: Number(gt=0, le=2.0) = SKIN_FRACTION
    # work proportional to what moves: bodies this far behind the roller axis whose
    # sphere centres move slower than freeze_speed_m_s are held like the base; a free body
    # faster than wake_speed_m_s within contact range releases them (None: never freeze)
    freeze_lag_m: Number(gt=0, le=0.2, optional=True) = 0.3e-3
    freeze_speed_m_s: Number(gt=0, le=10.0) = 1e-3
    wake_speed_m_s: Number(gt=0, le=100.0) = 1e-2
    # steady pile: the heap in front of the roller holds the dose of this much roller travel
    # (extra powder, beyond the dose of the travel), and the travel's dose is poured onto it
    # as the roller advances, so the heap keeps its size along the bed and does not grow
    # with it; None or 0: the whole dose is one heap before spreading
    steady_pile_m: Number(ge=0, le=0.2, optional=True) = None
    # layers spread onto layers: after each pass the platform drops by the layer thickness
    # and the next pass spreads a fresh dose onto the previous layers (held, woken like
    # frozen bodies); the measured layer is the last one
    layers: int = Field(1, ge=1, le=50)

    @model_serializer(mode="wrap")
    def _drop_identity_scales(self, handler):
        data = handler(self)
        if isinstance(data, dict) and self.pair_scales.is_identity:
            data.pop("pair_scales", None)
        return data

    @model_validator(mode="before")
    @classmethod
    def _legacy_rolling_model(cls, data):
        """`rolling_model = "epsd"` (the key of older case files) is `[contact] rolling = "epsd"`."""
        if isinstance(data, dict) and "rolling_model" in data:
            data = dict(data)
            contact = dict(data.get("contact") or {})
            if "rolling" in contact:
                raise ValueError("give the rolling model once: contact.rolling (rolling_model is its old name)")
            contact["rolling"] = data.pop("rolling_model")
            data["contact"] = contact
        return data

    @model_validator(mode="after")
    def _geometry(self):
        if self.steady_pile_m == 0:        # a TOML file cannot say None: 0 is "one heap"
            self.steady_pile_m = None
        if self.layer_thickness_m >= 0.5 * self.roller_diameter_m:
            raise ValueError(f"layer_thickness_m {self.layer_thickness_m} must be well below "
                             f"the roller radius {0.5 * self.roller_diameter_m}")
        if self.dose_factor is not None and self.powder_mass_kg is not None:
            raise ValueError("give dose_factor or powder_mass_kg, not both")
        lo, hi = self.psd_truncation
        if not (0 < lo < 0.1 and 0.9 < hi < 1):
            raise ValueError(f"psd_truncation {self.psd_truncation} needs 0 < lo < 0.1, 0.9 < hi < 1")
        return self

    @classmethod
    def build(cls, **kw) -> "SpreadCase":
        """Validated constructor that raises InputError (field, value, allowed)."""
        try:
            return cls(**kw)
        except ValidationError as exc:
            raise from_validation(exc, whole="case") from None

    @classmethod
    def from_toml(cls, path, **overrides) -> "SpreadCase":
        data = read_toml(path, "--case")
        data.update({k: v for k, v in overrides.items() if v is not None})
        return cls.build(**data)

    @property
    def roller_radius_m(self) -> float:
        return 0.5 * self.roller_diameter_m

    @property
    def travel_m(self) -> float:
        """Distance the roller axis travels while spreading."""
        return self.spread_distance_m if self.spread_distance_m is not None else self.bed_length_m

    @property
    def dosed_travel_m(self) -> float:
        """The travel the powder is dosed for: the roller's, plus the steady heap's."""
        return self.travel_m + (self.steady_pile_m or 0.0)

    def dosed_mass_kg(self, tap_density_kg_m3: float) -> Optional[float]:
        """Powder mass from the dose factor: dose x rho_tap x t x dosed travel x width (None
        if unset)."""
        if self.dose_factor is None:
            return None
        return (self.dose_factor * tap_density_kg_m3 * self.layer_thickness_m * self.dosed_travel_m
                * self.bed_width_m)


def verlet_skin_m(case: SpreadCase, r_min_m: float) -> float:
    """The Verlet skin of a run of `case` whose smallest sphere has radius r_min_m (both engines)."""
    return case.skin_fraction * r_min_m
