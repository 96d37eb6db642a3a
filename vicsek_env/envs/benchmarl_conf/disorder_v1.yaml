# BenchMARL task `disorder_v1`: vicsek/disorder-v1, disorder: reach S2_eps (phi <= eps) from a cohesive ordered flock, System I, open plane, n=40
# Keys: env_id, backend (numba | torch), dtype (float64 | float32; torch backend),
# max_steps (episode length and evaluation horizon: the id's own), overrides (VicsekParams /
# ControlConfig fields, e.g. n: 20).
env_id: vicsek/disorder-v1
backend: numba
dtype: float64
max_steps: 200
overrides: {}
