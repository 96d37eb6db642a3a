# BenchMARL task `order_open`: vicsek/order-open-v1, order: reach S1_alpha, System I, open plane
# Keys: env_id, backend (numba | torch), dtype (float64 | float32; torch backend),
# max_steps (episode length and evaluation horizon), overrides (VicsekParams /
# ControlConfig fields, e.g. n: 20).
env_id: vicsek/order-open-v1
backend: numba
dtype: float64
max_steps: 500
overrides: {}
