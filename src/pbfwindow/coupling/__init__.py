"""Stage 1 -> stage 2: the spread layer's particles as a solid-fraction bed on the thermal mesh."""
