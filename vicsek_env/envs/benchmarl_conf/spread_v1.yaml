# BenchMARL task `spread_v1`: vicsek/spread-v1, spread: reach d_theta >= pi from a cohesive ordered flock, System I, open plane, n=40
# Keys: env_id, backend (numba | torch), dtype (float64 | float32; torch backend),
# max_steps (episode length and evaluation horizon: the id's own), overrides (VicsekParams /
# ControlConfig fields, e.g. n: 20).
env_id: vicsek/spread-v1
backend: numba
dtype: float64
max_steps: 600
overrides: {}
