# BenchMARL task `disconnect_quiet_v1`: vicsek/disconnect-quiet-v1, disconnect: make G(t) not weakly connected from a flock, periodic, small noise eta=0.2
# Keys: env_id, backend (numba | torch), dtype (float64 | float32; torch backend),
# max_steps (episode length and evaluation horizon: the id's own), overrides (VicsekParams /
# ControlConfig fields, e.g. n: 20).
env_id: vicsek/disconnect-quiet-v1
backend: numba
dtype: float64
max_steps: 2600
overrides: {}
