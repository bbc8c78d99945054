# softplus(β=100) MLP with geometric initialisation (starts as the SDF of a sphere).
name: geometric
n_frequencies: 0
hidden: 128
n_layers: 4               # 4×128 beat 5×128 at equal time (make bench-points)
activation: softplus
softplus_beta: 100.0
init: geometric
init_radius: 0.5
skips: []
