"""The paper's Table II as rl-zoo3 hyperparameters, shared by the per-algorithm files in ``zoo_configs/``.

The values are the algorithm classes' defaults (see docs/algorithms.md); the configs repeat them so a
run's saved ``config.yml`` states them. ``n_envs`` counts env copies (4 CAVs, i.e. 4 VecEnv slots, each).
"""

from __future__ import annotations

from typing import Any

TABLE_II: dict[str, Any] = dict(
    policy="MlpPolicy",  # MADDPGPolicy, or AttentionMADDPGPolicy for the attention algorithms
    n_timesteps=480_000,  # agent transitions: about 2000 episodes (Table II) x <= 60 decisions x 4 CAVs
    n_envs=1,
    learning_rate=0.01,
    buffer_size=40_000,  # agent transitions: 10000 per CAV (Algorithm 3's D_i)
    batch_size=128,
    gamma=0.95,
    tau=0.01,
    train_freq=100,  # "steps per update": one update every 100 env steps...
    # gradient_steps left to the default: one gradient step per CAV and env copy per update
    learning_starts=1000,
    noise_type="normal",  # the exploration process G of Algorithm 3 (not given in the paper)
    noise_std=0.1,
)
