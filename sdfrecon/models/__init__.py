"""Networks: harmonic embedding, SDF network (colour network and densities come later)."""
