# BenchMARL task `order_leader_v1`: vicsek/order-leader-v1, order: reach S1_alpha, System I, periodic, everybody follows agent_0, eta=1.6
# Keys: env_id, backend (numba | torch), dtype (float64 | float32; torch backend),
# max_steps (episode length and evaluation horizon: the id's own), overrides (VicsekParams /
# ControlConfig fields, e.g. n: 20).
env_id: vicsek/order-leader-v1
backend: numba
dtype: float64
max_steps: 100
overrides: {}
