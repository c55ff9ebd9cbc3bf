"""layer.json and the pictures of one analysed layer, written atomically into --out."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ...io import inside, out_dir as _out_dir, write_json
from . import plots


def write_layer_report(state, quality, out_dir, *, roller_x_m=None, roller_radius_m=None) -> dict:
    """Write layer.json and the PNGs into out_dir; returns {name: path}.

    The velocity field is drawn when roller_x_m is given (or the state's meta has
    roller_x_m) and the state carries non-zero velocities.
    """
    root = _out_dir(out_dir)
    files = {}
    files["top_view"] = plots.plot_top_view(state, quality, inside(root, "layer_top_view.png"))
    files["cross_section"] = plots.plot_cross_section(state, inside(root, "layer_cross_section.png"),
                                                      x_range_m=quality.region_x_m)
    files["region_densities"] = plots.plot_region_densities(quality, inside(root, "layer_densities.png"))
    if quality.packing_z is not None:
        files["packing_in_depth"] = plots.plot_packing_in_depth(quality, inside(root, "layer_packing_z.png"))
    if roller_x_m is None:
        try:
            roller_x_m = float(state.meta["roller_x_m"])
        except (KeyError, TypeError, ValueError):
            roller_x_m = None
    if roller_x_m is not None and np.any(state.velocity_m_s != 0):
        files["velocity_field"] = plots.plot_velocity_field(
            state, roller_x_m=roller_x_m, roller_radius_m=roller_radius_m,
            path=inside(root, "layer_velocity.png"))
    data = quality.to_dict()
    data["figures"] = {k: Path(v).name for k, v in files.items()}
    files["json"] = str(write_json(inside(root, "layer.json"), data))
    return files
