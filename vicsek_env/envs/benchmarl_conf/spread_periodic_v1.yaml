# BenchMARL task `spread_periodic_v1`: vicsek/spread-periodic-v1, spread: reach d_theta >= pi from a flock, System I, periodic L=5
# Keys: env_id, backend (numba | torch), dtype (float64 | float32; torch backend),
# max_steps (episode length and evaluation horizon: the id's own), overrides (VicsekParams /
# ControlConfig fields, e.g. n: 20).
env_id: vicsek/spread-periodic-v1
backend: numba
dtype: float64
max_steps: 900
overrides: {}
