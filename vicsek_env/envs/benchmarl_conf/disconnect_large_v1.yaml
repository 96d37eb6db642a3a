# BenchMARL task `disconnect_large_v1`: vicsek/disconnect-large-v1, disconnect: make G(t) not weakly connected from a flock, periodic, n=100
# Keys: env_id, backend (numba | torch), dtype (float64 | float32; torch backend),
# max_steps (episode length and evaluation horizon: the id's own), overrides (VicsekParams /
# ControlConfig fields, e.g. n: 20).
env_id: vicsek/disconnect-large-v1
backend: numba
dtype: float64
max_steps: 1100
overrides: {}
