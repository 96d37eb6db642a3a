"""Science on the core: long runs with checkpoints, the paper's Section `sim` reproduced,
switching statistics and rare events of the noisy model."""
