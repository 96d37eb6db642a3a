# BenchMARL task `spread_bound_v1`: vicsek/spread-bound-v1, spread with the probability bound as objective: adaptive delta, reward 10 on reaching d_theta >= pi + 0.01 x mean_i log P(xi_i in [u_i +- delta_i]) per step, open plane, n=40
# Keys: env_id, backend (numba | torch), dtype (float64 | float32; torch backend),
# max_steps (episode length and evaluation horizon: the id's own), overrides (VicsekParams /
# ControlConfig fields, e.g. n: 20).
env_id: vicsek/spread-bound-v1
backend: numba
dtype: float64
max_steps: 1000
overrides: {}
