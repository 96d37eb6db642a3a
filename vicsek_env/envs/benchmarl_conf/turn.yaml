# BenchMARL task `turn`: vicsek/turn-v0, turn: steer the ordered flock to heading pi/2, System I, periodic, n=40
# Keys: env_id, backend (numba | torch), dtype (float64 | float32; torch backend),
# max_steps (episode length and evaluation horizon: the id's own), overrides (VicsekParams /
# ControlConfig fields, e.g. n: 20).
env_id: vicsek/turn-v0
backend: numba
dtype: float64
max_steps: 500
overrides: {}
