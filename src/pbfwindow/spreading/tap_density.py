"""Tapped density of the simulated powder (in the manner of ISO 3953 / ASTM B527), and the
Hausner ratio.

The cup, its fill and its strike-off are the poured cup's (`bulk_density`): the powder is
rained gently into the cup through still air (each body arrives at the speed of its Stokes
fall from the funnel, about its terminal velocity: 0.09 m/s for a 47 um PEEK sphere, a few
mm/s for the fines), settles, and is weighed: the *poured* density.  Then it is tapped:

* **A tap.**  The standards drop the cylinder `tap_height_m` (3 mm) onto an anvil.  In the
  cylinder's frame the free fall is weightless and the impact stops the cylinder at once,
  so the powder meets the cup bottom at sqrt(2 g h) = 0.243 m/s: each tap is an
  instantaneous downward velocity change of that size given to every free body, after
  which the powder settles under gravity and drag (the cup's settle criterion, at least
  `settle_min_s`, at most `settle_max_s`) and is struck off and weighed.
* **Until the density stops changing.**  rho_n is the density after tap n.  The test stops
  after tap n >= 2 K (K = `window_taps`) when the mean of the last K densities differs from
  the mean of the K before them by less than `tolerance` (relative): the tapped density
  is that last mean.  `max_taps` caps it (then `converged` is false).

What the equivalence leaves out, and why it is small here: the weightless fall itself
(25 ms for 3 mm; the contacts unload the few-pascal overburden, which at these stresses
moves the packing by elastic overlaps of ~1e-4 R), the cam's lift (an upward acceleration
of the same order as g for a few ms, which presses the bed like a short extra gravity),
the anvil's own elasticity (a real impact lasts ~0.1 ms and rings; here the cylinder stops
in no time), and the air that the compacting bed squeezes out (Stokes drag of still air on
each body, no pore flow).  The rate (~1-5 taps/s in the standards) does not enter: each tap
settles before the next.
"""

from __future__ import annotations

import math
import time
from typing import Optional

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from ..errors import InputError, from_validation
from ..io import write_csv
from ..stats import mean_halfwidth95
from .bulk_density import G, BulkDensityResult, BulkDensitySettings, BulkDensitySummary, check_seeds, pour, summarize


class TapSettings(BaseModel):
    """How the poured cup is tapped (SI units)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    tap_height_m: float = Field(3e-3, gt=0, le=0.05, description="drop of the cylinder per tap "
                                                                 "(ISO 3953 / ASTM B527: 3 mm)")
    max_taps: int = Field(60, ge=1, le=5000, description="stop after this many taps at most")
    window_taps: int = Field(5, ge=1, le=1000, description="K: the densities compared are the means of the last "
                                                           "K taps and of the K before")
    tolerance: float = Field(0.005, gt=0, lt=1, description="converged: those two means differ by less than "
                                                            "this fraction")
    settle_min_s: float = Field(0.5e-3, ge=0, le=1.0, description="settle at least this long after a tap")
    settle_max_s: float = Field(4e-3, gt=0, le=1.0, description="... and at most this long")

    @model_validator(mode="after")
    def _window(self):
        if self.settle_max_s < self.settle_min_s:
            raise ValueError(f"settle_max_s {self.settle_max_s} must be >= settle_min_s {self.settle_min_s}")
        return self

    @classmethod
    def build(cls, settings=None) -> "TapSettings":
        """From None / a dict / a model; bad values -> InputError (field, value, allowed)."""
        if isinstance(settings, cls):
            return settings
        try:
            return cls(**dict(settings or {}))
        except ValidationError as exc:
            raise from_validation(exc, "tap ") from None

    @property
    def tap_speed_m_s(self) -> float:
        """The powder's speed against the cup when the cylinder hits the anvil: sqrt(2 g h)."""
        return math.sqrt(2.0 * G * self.tap_height_m)


class TapDensityResult(BaseModel):
    """One simulated tap-density test: the poured cup, the density after every tap, the tapped
    density and the Hausner ratio."""

    model_config = ConfigDict(extra="forbid")
    material: str
    seed: int
    poured: BulkDensityResult = Field(description="the cup after the fill and settle, before any tap")
    poured_density_kg_m3: float
    tapped_density_kg_m3: float = Field(description="mean density over the last window_taps taps")
    tapped_density_g_cm3: float
    tapped_packing_fraction: float
    hausner_ratio: float = Field(description="tapped / poured density")
    tap_density_g_cm3: float = Field(description="the material's measured tap density")
    ratio_to_tap: float = Field(description="tapped DEM density / measured tap density")
    taps: int = Field(description="taps made")
    converged: bool = Field(description="the density stopped changing within max_taps")
    density_per_tap_kg_m3: list[float] = Field(description="after tap 1, 2, ... (the poured density before them)")
    packing_per_tap: list[float]
    settled_per_tap: list[bool] = Field(description="each tap's settle met the cup's criterion within settle_max_s")
    settle_time_per_tap_s: list[float]
    tap_speed_m_s: float
    simulated_time_s: float
    particles_lost: int
    wall_s: float
    taps_settings: TapSettings


def converged(densities, window: int, tolerance: float) -> bool:
    """The last `window` densities' mean differs from the `window` before them by < tolerance (relative)."""
    d = np.asarray(densities, float)
    if len(d) < 2 * window:
        return False
    last, before = d[-window:].mean(), d[-2 * window:-window].mean()
    return bool(abs(last - before) < tolerance * last)


def tapped_density(material: str = "peek", *, seed: int = 0, settings: BulkDensitySettings | dict | None = None,
                   taps: TapSettings | dict | None = None, progress: bool = False) -> TapDensityResult:
    """Fill and settle the cup (the poured density), then tap it until its density stops
    changing (module doc)."""
    t_wall = time.perf_counter()
    tp = TapSettings.build(taps)
    cup = pour(material, seed=seed, settings=settings, progress=progress)
    poured = cup.result(time.perf_counter() - t_wall)
    eng = cup.engine
    dv = tp.tap_speed_m_s
    rho, phi, ok, dur = [], [], [], []
    for n in range(1, tp.max_taps + 1):
        eng.bv[cup.moving, 2] -= dv
        t0 = eng.time_s
        ok.append(cup.settle(tp.settle_min_s, tp.settle_max_s, f"tap {n} {cup.material.key} s{seed}", progress))
        dur.append(eng.time_s - t0)
        box, m, p, _ = cup.strike_off()
        if box is None:
            raise InputError("fill_height_d50", cup.settings.fill_height_d50, f"after tap {n} the powder leaves less "
                             "than one D90 between the bottom and top margins; pour more")
        rho.append(m / ((box[1] - box[0]) * (box[3] - box[2]) * (box[5] - box[4])))
        phi.append(p)
        if converged(rho, tp.window_taps, tp.tolerance):
            break
    k = min(tp.window_taps, len(rho))
    rho_t = float(np.mean(rho[-k:]))
    tap = cup.material.powder.tap_density_kg_m3
    return TapDensityResult(
        material=cup.material.key, seed=int(seed), poured=poured, poured_density_kg_m3=poured.density_kg_m3,
        tapped_density_kg_m3=rho_t, tapped_density_g_cm3=rho_t / 1000.0, tapped_packing_fraction=float(np.mean(phi[-k:])),
        hausner_ratio=rho_t / poured.density_kg_m3, tap_density_g_cm3=tap / 1000.0, ratio_to_tap=rho_t / tap,
        taps=len(rho), converged=converged(rho, tp.window_taps, tp.tolerance), density_per_tap_kg_m3=rho,
        packing_per_tap=phi, settled_per_tap=ok, settle_time_per_tap_s=dur, tap_speed_m_s=dv, simulated_time_s=float(eng.time_s),
        particles_lost=int(eng.lost), wall_s=time.perf_counter() - t_wall, taps_settings=tp)


class TapDensitySummary(BaseModel):
    """Poured and tapped density over several seeds (tap_density.json)."""

    model_config = ConfigDict(extra="forbid")
    material: str
    poured_density_kg_m3: float
    tapped_density_kg_m3: float
    tapped_density_g_cm3: float
    tapped_density_ci95_kg_m3: Optional[float]       # None with one seed
    hausner_ratio: float = Field(description="mean tapped / mean poured density")
    tap_density_g_cm3: float
    ratio_to_tap: float
    seeds: list[int]
    runs: list[TapDensityResult]

    @property
    def poured(self) -> BulkDensitySummary:
        return summarize([r.poured for r in self.runs])


def summarize_taps(runs: list[TapDensityResult]) -> TapDensitySummary:
    """The mean poured and tapped densities of runs, with the tapped one's 95 % interval."""
    rho = np.array([r.tapped_density_kg_m3 for r in runs])
    poured = float(np.mean([r.poured_density_kg_m3 for r in runs]))
    tap = runs[0].tap_density_g_cm3
    return TapDensitySummary(material=runs[0].material, poured_density_kg_m3=poured,
                             tapped_density_kg_m3=float(rho.mean()), tapped_density_g_cm3=float(rho.mean()) / 1000.0,
                             tapped_density_ci95_kg_m3=mean_halfwidth95(rho) if len(rho) > 1 else None,
                             hausner_ratio=float(rho.mean()) / poured, tap_density_g_cm3=tap,
                             ratio_to_tap=float(rho.mean()) / 1000.0 / tap, seeds=[r.seed for r in runs], runs=runs)


def tap_density_over_seeds(material: str = "peek", *, seeds=(0,), settings=None, taps=None,
                           progress: bool = False) -> TapDensitySummary:
    """tapped_density for each seed, and the means."""
    seeds = check_seeds(seeds)
    st, tp = BulkDensitySettings.build(settings), TapSettings.build(taps)     # both checked before the first run
    return summarize_taps([tapped_density(material, seed=s, settings=st, taps=tp, progress=progress) for s in seeds])


def write_tap_csv(runs: list[TapDensityResult], path) -> str:
    """seed, tap (0: poured), density_kg_m3, packing_fraction: one row per seed and tap."""
    rows = []
    for r in runs:
        rows.append((r.seed, 0, r.poured_density_kg_m3, r.poured.packing_fraction))
        rows += [(r.seed, n, d, p) for n, (d, p) in enumerate(zip(r.density_per_tap_kg_m3, r.packing_per_tap), 1)]
    return str(write_csv(path, ("seed", "tap", "density_kg_m3", "packing_fraction"), rows))


def plot_taps(runs: list[TapDensityResult], path) -> str:
    """Density against the tap count, each seed, with its tapped density and the measured tap density."""
    from ..plotting import Figure, save_png
    fig = Figure(figsize=(5.4, 4.0))
    ax = fig.subplots()
    for r in runs:
        n = np.arange(len(r.density_per_tap_kg_m3) + 1)
        ax.plot(n, np.r_[r.poured_density_kg_m3, r.density_per_tap_kg_m3] / 1000.0, "-o", ms=2.5,
                label=f"seed {r.seed}: {r.tapped_density_g_cm3:.3f} (H = {r.hausner_ratio:.3f})")
    ax.axhline(runs[0].tap_density_g_cm3, color="k", ls="--", lw=1, label="measured tap density")
    ax.set_xlabel("taps")
    ax.set_ylabel("density (g/cm³)")
    ax.set_title(f"{runs[0].material}: tapped cup ({runs[0].taps_settings.tap_height_m * 1e3:g} mm drops)", fontsize=9)
    ax.legend(fontsize=7)
    return str(save_png(fig, path, dpi=120))
