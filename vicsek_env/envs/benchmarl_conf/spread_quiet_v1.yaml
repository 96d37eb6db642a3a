# BenchMARL task `spread_quiet_v1`: vicsek/spread-quiet-v1, spread: reach d_theta >= pi from a flock, System I, open, small noise eta=0.2
# Keys: env_id, backend (numba | torch), dtype (float64 | float32; torch backend),
# max_steps (episode length and evaluation horizon: the id's own), overrides (VicsekParams /
# ControlConfig fields, e.g. n: 20).
env_id: vicsek/spread-quiet-v1
backend: numba
dtype: float64
max_steps: 1400
overrides: {}
