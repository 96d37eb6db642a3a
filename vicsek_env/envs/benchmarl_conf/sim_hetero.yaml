# BenchMARL task `sim_hetero`: vicsek/sim-hetero-v0, the paper's `sim` setting (Fig 3): System I, r_i ~ U[0, 2], eta=0.6
# Keys: env_id, backend (numba | torch), dtype (float64 | float32; torch backend),
# max_steps (episode length and evaluation horizon: the id's own), overrides (VicsekParams /
# ControlConfig fields, e.g. n: 20).
env_id: vicsek/sim-hetero-v0
backend: numba
dtype: float64
max_steps: 500
overrides: {}
