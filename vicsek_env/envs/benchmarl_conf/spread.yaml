# BenchMARL task `spread`: vicsek/spread-v1, spread: reach d_theta >= pi from S1_eta, System I, open plane
# Keys: env_id, backend (numba | torch), dtype (float64 | float32; torch backend),
# max_steps (episode length and evaluation horizon), overrides (VicsekParams /
# ControlConfig fields, e.g. n: 20).
env_id: vicsek/spread-v1
backend: numba
dtype: float64
max_steps: 500
overrides: {}
