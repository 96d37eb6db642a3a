# BenchMARL task `order_quiet_v1`: vicsek/order-quiet-v1, order: reach S1_alpha, System II (System I needs eta > 1.49), small noise eta=0.2
# Keys: env_id, backend (numba | torch), dtype (float64 | float32; torch backend),
# max_steps (episode length and evaluation horizon: the id's own), overrides (VicsekParams /
# ControlConfig fields, e.g. n: 20).
env_id: vicsek/order-quiet-v1
backend: numba
dtype: float64
max_steps: 100
overrides: {}
