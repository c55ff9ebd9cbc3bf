"""Stage 2, laser sintering: the thermal FEM model, the thermo-mechanics, the melt pool
of one track, the (P, v) sweep, the laser window, calibration and validation.

Imports only the base modules (errors, io, sweep, plotting, materials), never the
spreading stage: a heterogeneous bed comes in as a field (thermal.bed.BedField) or
a builder of one, made by the caller (pbfwindow.coupling).
"""
