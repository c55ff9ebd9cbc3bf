"""Stage 1, powder spreading: the DEM engine, its LAMMPS backend, the layer analysis,
the spreading study and the spreading window (the optimal layer thickness).

Imports only the base modules (errors, io, particles, sweep, plotting, materials),
never the sintering stage.
"""
