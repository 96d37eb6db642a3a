# BenchMARL task `disorder_periodic_v1`: vicsek/disorder-periodic-v1, disorder: reach S2_eps from a flock, System I, periodic L=10
# Keys: env_id, backend (numba | torch), dtype (float64 | float32; torch backend),
# max_steps (episode length and evaluation horizon: the id's own), overrides (VicsekParams /
# ControlConfig fields, e.g. n: 20).
env_id: vicsek/disorder-periodic-v1
backend: numba
dtype: float64
max_steps: 1500
overrides: {}
