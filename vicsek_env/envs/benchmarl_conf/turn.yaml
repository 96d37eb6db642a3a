# BenchMARL task `turn`: vicsek/turn-v0, turn: steer the ordered flock to heading pi/2, System I, periodic
# Keys: env_id, backend (numba | torch), dtype (float64 | float32; torch backend),
# max_steps (episode length and evaluation horizon), overrides (VicsekParams /
# ControlConfig fields, e.g. n: 20).
env_id: vicsek/turn-v0
backend: numba
dtype: float64
max_steps: 500
overrides: {}
