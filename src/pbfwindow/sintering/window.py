"""The sintering window (METHOD 4): from a melt-pool table to laser parameters.

Pure logic, no simulation.  A (P, v) sweep gives melt pools; their width w,
depth d and HAZ are fitted as a*ln(E_P) + b and the peak temperature as
a*E_P + b, with E_P = P / (Phi v) the areal energy density.  From the fits and a
layer thickness t:

* window    = the E_P where t < d < 2t and T_max lies in the stable sintering
              region (SSR, melt end .. decomposition onset);
* contour   = the E_P in the window with the smallest HAZ (the HAZ shrinks as
              E_P grows, so the highest E_P), beam offset = w / 2 there;
* interior  = the E_P where d = 1.5 t (it must also satisfy the SSR), maximum
              hatch spacing = w there (the hatch must stay below it);
* operating point = at a fixed E_P the highest scan speed the machine allows
              (P = E_P Phi v within the power and speed limits) is the most
              productive.

The fits are only trusted inside the swept E_P range: a window edge, contour or
interior energy density outside it raises InputError (extend the sweep), unless
`extrapolate=True` asks for a flagged extrapolation.  Units at the edges are the
process engineer's (mm, mm/s, W, J/mm^2, degrees C), as in the CSV/JSON files.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from ..errors import InputError, require_positive
from ..io import read_csv, read_json
from ..materials import Material, load_material
from .laser import SPOT_DIAMETER_MM, energy_density_J_mm2, machine_limits, operating_point
from .melt_pool import MELT_POOL_COLUMNS

SSR_PEEK_C = (383.5, 588.07)      # METHOD 1.3: melt end .. decomposition onset of PEEK

LOG, LINEAR = "log", "linear"
FORMS = {LOG: "a*ln(E_J_mm2) + b", LINEAR: "a*E_J_mm2 + b"}

# quantity -> (fit form, unit) of METHOD 4
FIT_FORMS = {
    "width_mm": LOG,
    "depth_mm": LOG,
    "haz_mm": LOG,
    "peak_temperature_C": LINEAR,
}
REQUIRED_FITS = ("width_mm", "depth_mm", "peak_temperature_C")

# relative slack when comparing an energy density with the swept range (round-off only)
_RANGE_RTOL = 1e-9
# a given energy_density_J_mm2 may differ from P / (Phi v) by rounding, not more
_E_CONSISTENCY_RTOL = 0.05


# ----------------------------------------------------------------------------- basics

def _x(form: str, e):
    """The regressor of a fit form: ln(E) for the log law, E for the linear one."""
    e = np.asarray(e, dtype=float)
    return np.log(e) if form == LOG else e


def fit_value(fit: Mapping, energy_density):
    """Evaluate a fit {"a","b","form"} at energy density E (J/mm^2)."""
    y = fit["a"] * _x(fit["form"], energy_density) + fit["b"]
    return float(y) if np.ndim(y) == 0 else y


def fit_inverse(fit: Mapping, value: float) -> float:
    """The energy density where a monotone fit reaches `value` (inf/0 if never)."""
    a, b, form = float(fit["a"]), float(fit["b"]), fit["form"]
    if a == 0.0:
        raise ZeroDivisionError("a constant fit has no inverse")
    x = (value - b) / a
    if form == LOG:
        return math.exp(x) if x < 700.0 else math.inf
    return x


def _least_squares(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """Straight-line least squares y = a x + b and its coefficient of determination."""
    A = np.column_stack([x, np.ones_like(x)])
    (a, b), *_ = np.linalg.lstsq(A, y, rcond=None)
    res = y - (a * x + b)
    ss_res = float(res @ res)
    dev = y - y.mean()
    ss_tot = float(dev @ dev)
    # all y equal: the fit is exact (ss_res is round-off), R^2 = 1 by convention
    r2 = 1.0 - ss_res / ss_tot if ss_tot > 0.0 else 1.0
    return float(a), float(b), float(r2)


# ----------------------------------------------------------------------------- fits

def melt_pool_arrays(rows, spot_diameter_mm: float) -> dict[str, np.ndarray]:
    """Columns of a melt-pool table as float arrays, validated (E_P filled in from P, v)."""
    if isinstance(rows, Mapping) or not isinstance(rows, Sequence) or isinstance(rows, (str, bytes)):
        raise InputError("melt pool rows", type(rows).__name__, "must be a list of row mappings")
    if len(rows) < 2:
        raise InputError("melt pool rows", len(rows), "need at least 2 rows to fit")
    cols: dict[str, list[float]] = {c: [] for c in MELT_POOL_COLUMNS}
    for i, row in enumerate(rows):
        if not isinstance(row, Mapping):
            raise InputError(f"melt pool row {i}", row, "must be a mapping of column -> value")
        for c in MELT_POOL_COLUMNS:
            v = row.get(c, None)
            if v is None or v == "":
                if c in ("energy_density_J_mm2", "haz_mm"):
                    v = math.nan          # E is computed below; HAZ may be absent
                else:
                    raise InputError(f"melt pool row {i} column {c}", v, "must be present")
            try:
                v = float(v)
            except (TypeError, ValueError):
                raise InputError(f"melt pool row {i} column {c}", v, "must be a number") from None
            cols[c].append(v)
    a = {c: np.asarray(v, dtype=float) for c, v in cols.items()}
    for c in ("power_W", "speed_mm_s"):
        bad = ~(np.isfinite(a[c]) & (a[c] > 0))
        if bad.any():
            i = int(np.argmax(bad))
            raise InputError(f"melt pool row {i} column {c}", a[c][i], "must be a finite number > 0")
    for c in ("width_mm", "depth_mm", "peak_temperature_C"):
        bad = ~np.isfinite(a[c])
        if c != "peak_temperature_C":
            bad |= a[c] < 0
        if bad.any():
            i = int(np.argmax(bad))
            raise InputError(f"melt pool row {i} column {c}", a[c][i],
                             "must be a finite number" + (" >= 0" if c != "peak_temperature_C" else ""))
    haz = a["haz_mm"]
    bad = np.isinf(haz) | (np.isfinite(haz) & (haz < 0))
    if bad.any():
        i = int(np.argmax(bad))
        raise InputError(f"melt pool row {i} column haz_mm", haz[i], "must be a finite number >= 0 or empty")
    e_pv = energy_density_J_mm2(a["power_W"], a["speed_mm_s"], spot_diameter_mm)
    e = a["energy_density_J_mm2"]
    given = np.isfinite(e)
    if np.any(given & (e <= 0)):
        i = int(np.argmax(given & (e <= 0)))
        raise InputError(f"melt pool row {i} column energy_density_J_mm2", e[i], "must be > 0")
    off = given & (np.abs(e - e_pv) > _E_CONSISTENCY_RTOL * e_pv)
    if off.any():
        i = int(np.argmax(off))
        raise InputError(f"melt pool row {i} column energy_density_J_mm2", e[i],
                         f"must equal power_W / (spot_diameter_mm * speed_mm_s) = {e_pv[i]:.6g} "
                         f"within {_E_CONSISTENCY_RTOL:.0%} (spot diameter {spot_diameter_mm} mm)")
    a["energy_density_J_mm2"] = np.where(given, e, e_pv)
    return a


def fit_melt_pools(rows, *, spot_diameter_mm: float = SPOT_DIAMETER_MM) -> dict:
    """Least-squares fits of METHOD 4 over a melt-pool table.

    rows: mappings with power_W, speed_mm_s, energy_density_J_mm2 (computed from
    P, v when empty), width_mm, depth_mm, peak_temperature_C, haz_mm (may be
    empty).  Returns {quantity: {"a", "b", "r2", "form", "equation", "n_points",
    "energy_density_range_J_mm2"}} for width_mm, depth_mm, peak_temperature_C and,
    when at least two rows carry it, haz_mm.

    Rows where nothing melted (w or d = 0) enter only the T_max fit: a log law
    cannot represent "no melt pool", and those rows say nothing about w, d or the
    HAZ except that the layer is not melted through there.
    """
    phi = require_positive("spot_diameter_mm", spot_diameter_mm)
    col = melt_pool_arrays(rows, phi)
    e = col["energy_density_J_mm2"]
    melted = (col["width_mm"] > 0) & (col["depth_mm"] > 0)
    fits = {}
    for q, form in FIT_FORMS.items():
        use = np.ones_like(e, dtype=bool) if q == "peak_temperature_C" else melted.copy()
        if q == "haz_mm":
            use &= np.isfinite(col["haz_mm"])
        y = col[q][use]
        x_e = e[use]
        if np.unique(x_e).size < 2:
            if q == "haz_mm":
                continue                      # optional: no HAZ fit without HAZ data
            what = "rows" if q == "peak_temperature_C" else "rows with a melt pool (width and depth > 0)"
            raise InputError(f"melt pool fit {q}", int(use.sum()),
                             f"needs {what} at 2 or more distinct energy densities")
        a, b, r2 = _least_squares(_x(form, x_e), y)
        fits[q] = {"a": a, "b": b, "r2": r2, "form": form,
                   "equation": f"{q} = {FORMS[form]}",
                   "n_points": int(use.sum()),
                   "energy_density_range_J_mm2": [float(x_e.min()), float(x_e.max())]}
    return fits


# ----------------------------------------------------------------------------- window

def _check_fits(fits) -> dict:
    if not isinstance(fits, Mapping):
        raise InputError("fits", type(fits).__name__, "must be a mapping of quantity -> fit")
    out = {}
    for q in REQUIRED_FITS + ("haz_mm",):
        f = fits.get(q)
        if f is None:
            if q == "haz_mm":
                continue
            raise InputError("fits", sorted(fits), f"must contain {list(REQUIRED_FITS)}")
        if not isinstance(f, Mapping):
            raise InputError(f"fits.{q}", f, "must be a mapping with a, b, form")
        for k in ("a", "b"):
            try:
                v = float(f.get(k))
            except (TypeError, ValueError):
                raise InputError(f"fits.{q}.{k}", f.get(k), "must be a finite number") from None
            if not math.isfinite(v):
                raise InputError(f"fits.{q}.{k}", f.get(k), "must be a finite number")
        form = f.get("form", FIT_FORMS[q])
        if form not in FORMS:
            raise InputError(f"fits.{q}.form", form, f"must be one of {sorted(FORMS)}")
        out[q] = dict(f, a=float(f["a"]), b=float(f["b"]), form=form)
    for q, what in (("depth_mm", "melt depth"), ("peak_temperature_C", "peak temperature"),
                    ("width_mm", "melt width")):
        if not out[q]["a"] > 0.0:
            raise InputError(f"fits.{q}.a", out[q]["a"],
                             f"must be > 0: the {what} must increase with energy density "
                             "(check the sweep: a non-increasing fit cannot bound a window)")
    return out


def _bound_E(fit: Mapping, value: float) -> float:
    """E where an increasing fit reaches value; 0 when it is above it for every E > 0."""
    e = fit_inverse(fit, value)
    return max(e, 0.0)


def _in_range(e: float, rng: tuple[float, float]) -> bool:
    lo, hi = rng
    return lo * (1.0 - _RANGE_RTOL) <= e <= hi * (1.0 + _RANGE_RTOL)


def derive_window(fits, *, layer_thickness_mm: float, ssr_C=SSR_PEEK_C, swept_range_J_mm2,
                  spot_diameter_mm: float = SPOT_DIAMETER_MM, power_min_W=None, power_max_W=None,
                  speed_min_mm_s=None, speed_max_mm_s=None, extrapolate: bool = False,
                  require_interior: bool = True) -> dict:
    """The window, contour and interior parameters of METHOD 4 from fitted melt pools.

    require_interior=False: a window whose interior point d = 1.5 t lies outside the
    SSR is still returned (window and contour are valid), with interior =
    {"feasible": False, "reason": ..., the energy density and T_max there}.

    Returns the window.json structure: layer_thickness_mm, fits, contour
    {energy_density_J_mm2, melt_width_mm, beam_offset_mm, ...}, interior
    {energy_density_J_mm2, melt_width_mm, max_hatch_mm, ...}, window
    {energy_density_min_J_mm2, energy_density_max_J_mm2, binding_min, binding_max},
    plus the constraint bounds, the SSR, the swept range and the machine limits.
    Raises InputError for non-increasing fits, an empty window (naming the
    constraints that conflict), an interior point outside the SSR, and energy
    densities outside the swept range (unless extrapolate=True).
    """
    t = require_positive("layer_thickness_mm", layer_thickness_mm)
    phi = require_positive("spot_diameter_mm", spot_diameter_mm)
    try:
        T_melt, T_decomp = (float(v) for v in ssr_C)
    except (TypeError, ValueError):
        raise InputError("ssr_C", ssr_C, "must be two temperatures (melt end, decomposition) in C") from None
    if not (math.isfinite(T_melt) and math.isfinite(T_decomp) and T_melt < T_decomp):
        raise InputError("ssr_C", ssr_C, "must be two finite temperatures with melt end < decomposition")
    try:
        e_lo, e_hi = (float(v) for v in swept_range_J_mm2)
    except (TypeError, ValueError):
        raise InputError("swept_range_J_mm2", swept_range_J_mm2, "must be (min, max) energy density") from None
    if not (math.isfinite(e_lo) and math.isfinite(e_hi) and 0.0 < e_lo < e_hi):
        raise InputError("swept_range_J_mm2", swept_range_J_mm2, "must be finite with 0 < min < max")
    machine = machine_limits(power_min_W, power_max_W, speed_min_mm_s, speed_max_mm_s)
    f = _check_fits(fits)
    fd, ft, fw = f["depth_mm"], f["peak_temperature_C"], f["width_mm"]
    swept = (e_lo, e_hi)

    # each constraint as the energy density where it starts or stops holding
    constraints = {
        "depth_min": {"condition": "d > t", "depth_mm": t, "energy_density_J_mm2": _bound_E(fd, t)},
        "depth_interior": {"condition": "d = 1.5 t", "depth_mm": 1.5 * t,
                           "energy_density_J_mm2": _bound_E(fd, 1.5 * t)},
        "depth_max": {"condition": "d < 2 t", "depth_mm": 2.0 * t,
                      "energy_density_J_mm2": _bound_E(fd, 2.0 * t)},
        "peak_temperature_min": {"condition": "T_max >= melt end", "peak_temperature_C": T_melt,
                                 "energy_density_J_mm2": _bound_E(ft, T_melt)},
        "peak_temperature_max": {"condition": "T_max <= decomposition onset", "peak_temperature_C": T_decomp,
                                 "energy_density_J_mm2": _bound_E(ft, T_decomp)},
    }
    for c in constraints.values():
        c["in_swept_range"] = _in_range(c["energy_density_J_mm2"], swept)
    E = {k: c["energy_density_J_mm2"] for k, c in constraints.items()}

    lower = {"depth_min": E["depth_min"], "peak_temperature_min": E["peak_temperature_min"]}
    upper = {"depth_max": E["depth_max"], "peak_temperature_max": E["peak_temperature_max"]}
    binding_min = max(lower, key=lower.get)
    binding_max = min(upper, key=upper.get)
    w_min, w_max = lower[binding_min], upper[binding_max]
    if not w_min < w_max:
        _raise_empty(E, t, (T_melt, T_decomp), swept)

    extrapolated = []

    def _check_swept(name: str, e: float):
        if _in_range(e, swept):
            return
        if not extrapolate:
            raise InputError(name, round(e, 8),
                             f"must lie in the swept energy-density range [{e_lo:.6g}, {e_hi:.6g}] J/mm2",
                             "the fits are not trusted outside the sweep: add (P, v) points that reach it, "
                             "or pass extrapolate=True")
        extrapolated.append(name)

    _check_swept("window.energy_density_min_J_mm2", w_min)
    _check_swept("window.energy_density_max_J_mm2", w_max)

    # contour: the smallest HAZ in the window; by METHOD 4 it shrinks with E_P (highest E_P)
    fh = f.get("haz_mm")
    if fh is not None and fh["a"] > 0.0:
        e_c, criterion = w_min, "smallest HAZ (the HAZ fit grows with E_P here: lowest E_P of the window)"
    else:
        e_c, criterion = w_max, "highest E_P of the window (the HAZ shrinks as E_P grows)"
    _check_swept("contour.energy_density_J_mm2", e_c)

    # interior: d = 1.5 t, which must also keep T_max in the SSR
    e_i = E["depth_interior"]
    interior_error = None
    if not (E["peak_temperature_min"] <= e_i <= E["peak_temperature_max"]):
        T_i = fit_value(ft, e_i)
        interior_error = InputError(
            "interior.energy_density_J_mm2", round(e_i, 8),
            f"gives d = 1.5 t = {1.5 * t:.6g} mm but T_max = {T_i:.1f} C, outside the SSR "
            f"[{T_melt}, {T_decomp}] C (needs E_P in [{E['peak_temperature_min']:.6g}, "
            f"{E['peak_temperature_max']:.6g}] J/mm2)", "no interior parameters exist for this layer thickness")
        if require_interior:
            raise interior_error
    else:
        _check_swept("interior.energy_density_J_mm2", e_i)

    def _point(e: float, what: str) -> dict:
        w = fit_value(fw, e)
        if not w > 0.0:
            raise InputError(f"{what}.melt_width_mm", w,
                             "must be > 0: the width fit predicts no melt pool at this energy density")
        p = {"energy_density_J_mm2": e, "melt_width_mm": w, "depth_mm": fit_value(fd, e),
             "peak_temperature_C": fit_value(ft, e)}
        if fh is not None:
            p["haz_mm"] = fit_value(fh, e)
        op = operating_point(e, spot_diameter_mm=phi, what=what, **machine)
        if op is not None:
            p.update(op)
        return p

    contour = _point(e_c, "contour")
    contour["beam_offset_mm"] = 0.5 * contour["melt_width_mm"]
    contour["criterion"] = criterion
    if interior_error is None:
        interior = _point(e_i, "interior")
        interior["max_hatch_mm"] = interior["melt_width_mm"]
        interior["criterion"] = "d = 1.5 t, T_max in the SSR; the hatch spacing must stay below max_hatch_mm"
        interior["feasible"] = True
    else:
        interior = {"feasible": False, "energy_density_J_mm2": e_i, "depth_mm": 1.5 * t,
                    "peak_temperature_C": fit_value(ft, e_i), "reason": str(interior_error)}

    return {
        "layer_thickness_mm": t,
        "spot_diameter_mm": phi,
        "ssr_C": [T_melt, T_decomp],
        "swept_range_J_mm2": [e_lo, e_hi],
        "fits": {q: dict(v) for q, v in f.items()},
        "constraints": constraints,
        "window": {"energy_density_min_J_mm2": w_min, "energy_density_max_J_mm2": w_max,
                   "binding_min": binding_min, "binding_max": binding_max},
        "contour": contour,
        "interior": interior,
        "machine": machine,
        "extrapolated": extrapolated,
    }


def _raise_empty(E: dict, t: float, ssr: tuple[float, float], swept: tuple[float, float]):
    """Explain which constraints leave no energy density."""
    d_rng = f"({E['depth_min']:.6g}, {E['depth_max']:.6g})"
    T_rng = f"[{E['peak_temperature_min']:.6g}, {E['peak_temperature_max']:.6g}]"
    if E["peak_temperature_max"] <= E["depth_min"]:
        why = (f"T_max reaches the decomposition onset {ssr[1]} C at E_P = {E['peak_temperature_max']:.6g} "
               f"J/mm2, before the layer is melted through (d = t = {t:.6g} mm at {E['depth_min']:.6g} J/mm2)")
    elif E["depth_max"] <= E["peak_temperature_min"]:
        why = (f"the melt depth exceeds 2 t = {2 * t:.6g} mm at E_P = {E['depth_max']:.6g} J/mm2, before "
               f"T_max reaches the melt end {ssr[0]} C (at {E['peak_temperature_min']:.6g} J/mm2)")
    else:  # pragma: no cover - two intervals on a line either overlap or one lies beyond the other
        why = "the constraints do not overlap"
    raise InputError("sintering window", "empty",
                     f"the depth band t < d < 2t needs E_P in {d_rng} J/mm2 but T_max in the SSR "
                     f"[{ssr[0]}, {ssr[1]}] C needs E_P in {T_rng} J/mm2: {why}",
                     f"swept range [{swept[0]:.6g}, {swept[1]:.6g}] J/mm2; a thinner or thicker layer, "
                     "or another material, may have a window")


# ----------------------------------------------------------------------------- convenience

def swept_range(rows, *, spot_diameter_mm: float = SPOT_DIAMETER_MM) -> tuple[float, float]:
    """(min, max) energy density of a melt-pool table, J/mm^2."""
    e = melt_pool_arrays(rows, require_positive("spot_diameter_mm", spot_diameter_mm))["energy_density_J_mm2"]
    return float(e.min()), float(e.max())


RISK_MAX_FRACTION = 0.05   # default: at most 5 % of a track not fused through / over-sintered


def risk_window(rows, window: dict, *, max_lack_of_fusion: float = RISK_MAX_FRACTION,
                max_over_sintering: float = RISK_MAX_FRACTION,
                spot_diameter_mm: float = SPOT_DIAMETER_MM) -> dict | None:
    """The window judged by risk along the track, not by the mean pool (issue 7).

    On a heterogeneous bed the depth varies along a track, so a mean depth inside
    t < d < 2t can still leave stretches unfused (d < t) or over-sintered (d > 2t).
    From the swept tracks' fractions (columns lack_of_fusion_fraction,
    over_sintering_fraction): E_lof = the lowest swept E_P from which on every swept
    track keeps lack of fusion <= max_lack_of_fusion, E_over = the highest swept E_P
    up to which every track keeps over-sintering <= max_over_sintering (envelopes:
    conservative, no fit of a noisy fraction).  The risk window is the mean window
    cut to [E_lof, E_over]; None when the rows carry no fractions.
    """
    cols = ("lack_of_fusion_fraction", "over_sintering_fraction")
    if not rows or any(c not in r for r in rows for c in cols):
        return None
    e = np.array([energy_density_J_mm2(float(r["power_W"]), float(r["speed_mm_s"]), spot_diameter_mm)
                  for r in rows])
    lof = np.array([float(r[cols[0]]) for r in rows])
    over = np.array([float(r[cols[1]]) for r in rows])
    order = np.argsort(e)
    e, lof, over = e[order], lof[order], over[order]
    bad_lof = np.nonzero(lof > max_lack_of_fusion)[0]
    e_lof = float(e[0]) if len(bad_lof) == 0 else (float(e[bad_lof[-1] + 1]) if bad_lof[-1] + 1 < len(e) else None)
    bad_over = np.nonzero(over > max_over_sintering)[0]
    e_over = float(e[-1]) if len(bad_over) == 0 else (float(e[bad_over[0] - 1]) if bad_over[0] > 0 else None)
    w = window["window"]
    lo = None if e_lof is None else max(w["energy_density_min_J_mm2"], e_lof)
    hi = None if e_over is None else min(w["energy_density_max_J_mm2"], e_over)
    ok = lo is not None and hi is not None and lo < hi

    def inside(x):
        return bool(ok and lo - 1e-12 <= x <= hi + 1e-12)

    return {"max_lack_of_fusion_fraction": max_lack_of_fusion, "max_over_sintering_fraction": max_over_sintering,
            "energy_density_lack_of_fusion_ok_from_J_mm2": e_lof,
            "energy_density_over_sintering_ok_to_J_mm2": e_over,
            "energy_density_min_J_mm2": lo if ok else None, "energy_density_max_J_mm2": hi if ok else None,
            "empty": not ok,
            "contour_inside": inside(window["contour"]["energy_density_J_mm2"]),
            "interior_inside": inside(window["interior"]["energy_density_J_mm2"])}


def window_from_melt_pools(rows, *, layer_thickness_mm: float, material="peek",
                           spot_diameter_mm: float = SPOT_DIAMETER_MM, **limits) -> dict:
    """fit_melt_pools + derive_window, with the SSR from the material and the swept
    range from the rows, plus `risk` (risk_window) when the rows carry the along-track
    fractions.  `limits`: power_min_W, power_max_W, speed_min_mm_s, speed_max_mm_s,
    extrapolate (see derive_window)."""
    mat = material if isinstance(material, Material) else load_material(material)
    fits = fit_melt_pools(rows, spot_diameter_mm=spot_diameter_mm)
    win = derive_window(fits, layer_thickness_mm=layer_thickness_mm, ssr_C=mat.ssr_C,
                        swept_range_J_mm2=swept_range(rows, spot_diameter_mm=spot_diameter_mm),
                        spot_diameter_mm=spot_diameter_mm, **limits)
    win["material"] = mat.key
    risk = risk_window(rows, win, spot_diameter_mm=spot_diameter_mm)
    if risk is not None:
        win["risk"] = risk
    if not isinstance(material, Material) and str(material).lower() != mat.key:
        win["material_file"] = str(Path(material).resolve())      # a user TOML
    return win


def read_melt_pools(path) -> list[dict]:
    """Rows of a melt_pools.csv (columns MELT_POOL_COLUMNS; haz_mm and E may be empty)."""
    rows = read_csv(path, required=("power_W", "speed_mm_s", "width_mm", "depth_mm",
                                    "peak_temperature_C"), what="melt pool file")
    for r in rows:
        for c in ("energy_density_J_mm2", "haz_mm"):
            if isinstance(r.get(c), str) and r[c] != "":
                raise InputError(f"melt pool file column {c}", r[c], "must be a number or empty")
    return rows


WINDOW_KEYS = {
    "window": ("energy_density_min_J_mm2", "energy_density_max_J_mm2"),
    "contour": ("energy_density_J_mm2", "melt_width_mm", "beam_offset_mm"),
    "interior": ("energy_density_J_mm2", "melt_width_mm", "max_hatch_mm"),
}


def check_window(window, source: str = "window") -> dict:
    """Validate the window.json structure (as written by derive_window)."""
    if not isinstance(window, Mapping):
        raise InputError(source, type(window).__name__, "must be a JSON object (window.json)")
    try:
        t = float(window["layer_thickness_mm"])
    except (KeyError, TypeError, ValueError):
        raise InputError(f"{source}.layer_thickness_mm", window.get("layer_thickness_mm"),
                         "must be a number > 0") from None
    require_positive(f"{source}.layer_thickness_mm", t)
    for sec, keys in WINDOW_KEYS.items():
        s = window.get(sec)
        if not isinstance(s, Mapping):
            raise InputError(f"{source}.{sec}", s, f"must be an object with {list(keys)}")
        if sec == "interior" and s.get("feasible") is False:   # a window without interior point
            keys = ("energy_density_J_mm2",)
        for k in keys:
            v = s.get(k)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise InputError(f"{source}.{sec}.{k}", v, "must be a finite number > 0")
    w = window["window"]
    if not w["energy_density_min_J_mm2"] < w["energy_density_max_J_mm2"]:
        raise InputError(f"{source}.window", dict(w), "needs energy_density_min_J_mm2 < energy_density_max_J_mm2")
    return dict(window)


def load_window(path) -> dict:
    """Read and check a window.json."""
    return check_window(read_json(path, what="window file"), source=str(path))
