# BenchMARL task `spread_bound_v2`: vicsek/spread-bound-v2, spread with the probability bound as the objective: adaptive delta, 100 on reaching d_theta >= pi (the episode ends there) + 0.05 x each step's mean_i log P(xi_i in [u_i +- delta_i]), open plane, n=40
# Keys: env_id, backend (numba | torch), dtype (float64 | float32; torch backend),
# max_steps (episode length and evaluation horizon: the id's own), overrides (VicsekParams /
# ControlConfig fields, e.g. n: 20).
env_id: vicsek/spread-bound-v2
backend: numba
dtype: float64
max_steps: 600
overrides: {}
