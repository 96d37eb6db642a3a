# BenchMARL task `sim`: vicsek/sim-v0, the paper's `sim` setting (Fig 1): System I, L=5, v=0.01, r=1, eta=0.6, n=40
# Keys: env_id, backend (numba | torch), dtype (float64 | float32; torch backend),
# max_steps (episode length and evaluation horizon: the id's own), overrides (VicsekParams /
# ControlConfig fields, e.g. n: 20).
env_id: vicsek/sim-v0
backend: numba
dtype: float64
max_steps: 500
overrides: {}
