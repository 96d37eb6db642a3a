# BenchMARL task `order_v1`: vicsek/order-v1, order: reach S1_alpha (all |theta_i| <= alpha/2), System I, periodic L=5, n=40, eta=1.6
# Keys: env_id, backend (numba | torch), dtype (float64 | float32; torch backend),
# max_steps (episode length and evaluation horizon: the id's own), overrides (VicsekParams /
# ControlConfig fields, e.g. n: 20).
env_id: vicsek/order-v1
backend: numba
dtype: float64
max_steps: 100
overrides: {}
