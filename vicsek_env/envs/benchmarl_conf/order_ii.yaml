# BenchMARL task `order_ii`: vicsek/order-II-v0, order: reach S1_alpha, System II (linear mean, `model2`), periodic, eta=0.5
# Keys: env_id, backend (numba | torch), dtype (float64 | float32; torch backend),
# max_steps (episode length and evaluation horizon: the id's own), overrides (VicsekParams /
# ControlConfig fields, e.g. n: 20).
env_id: vicsek/order-II-v0
backend: numba
dtype: float64
max_steps: 500
overrides: {}
