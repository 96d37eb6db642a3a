# BenchMARL task `turn_small`: vicsek/turn-small-v0, turn: steer the ordered flock to heading pi/2, n=10
# Keys: env_id, backend (numba | torch), dtype (float64 | float32; torch backend),
# max_steps (episode length and evaluation horizon: the id's own), overrides (VicsekParams /
# ControlConfig fields, e.g. n: 20).
env_id: vicsek/turn-small-v0
backend: numba
dtype: float64
max_steps: 100
overrides: {}
