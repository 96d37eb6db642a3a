"""The RL front-ends over the one control engine: the PettingZoo parallel env, the Gymnasium
centralised form, the SB3 VecEnv (``vicsek_env.envs.vec_env``, extra ``train``) and rendering.

Importing this package registers every id of ``vicsek_env.registry`` with PettingZoo
(``vicsek/<task>-v<k>``) and Gymnasium (``vicsek_env/<task>-v<k>``).
"""

from vicsek_env.envs.parallel_env import ResetNeeded, VicsekParallelEnv
from vicsek_env.registry import register_all

register_all()

__all__ = ["VicsekParallelEnv", "ResetNeeded", "register_all"]
