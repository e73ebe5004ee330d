"""sb3-magaddpg: MA-GA-DDPG for connected automated vehicles at unsignalized intersections.

Importing the package registers the gymnasium ids ``sb3_magaddpg/Intersection-*-v2``.
"""

from sb3_magaddpg.envs import register_envs
from sb3_magaddpg.maddpg import MADDPG, MAGADDPG, AttentionMADDPG
from sb3_magaddpg.make_env import make_parallel_env, make_vec_env

__version__ = "0.1.0"

register_envs()

__all__ = ["MADDPG", "MAGADDPG", "AttentionMADDPG", "__version__", "make_parallel_env", "make_vec_env"]
