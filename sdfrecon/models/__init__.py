"""Networks: harmonic embedding, SDF network, colour network (:mod:`.color_net`) and SDF-to-density
maps (:mod:`.density`)."""
