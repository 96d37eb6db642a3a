# BenchMARL task `disorder_bound_v2`: vicsek/disorder-bound-v2, disorder with the probability bound as the objective: adaptive delta, 100 on reaching S2_eps (the episode ends there) + 0.05 x each step's mean_i log P(xi_i in [u_i +- delta_i]), open plane, n=40
# Keys: env_id, backend (numba | torch), dtype (float64 | float32; torch backend),
# max_steps (episode length and evaluation horizon: the id's own), overrides (VicsekParams /
# ControlConfig fields, e.g. n: 20).
env_id: vicsek/disorder-bound-v2
backend: numba
dtype: float64
max_steps: 200
overrides: {}
