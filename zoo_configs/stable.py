"""A stable alternative to the paper's Table II settings: ``--conf-file zoo_configs/stable.py``.

Table II's settings drive the DDPG actors to saturation on our intersection (full throttle or
standstill; see docs/algorithms.md for the evidence). What made the difference is the discount: with
one decision every 0.5 s, gamma 0.95 looks about 10 s ahead and the arrival reward is too far; gamma 0.99.
The rest: lr 1e-3, a larger buffer, an update every 8 env steps (instead of 100), more exploration noise,
and the MADDPG reference code's actor penalty ``1e-3 * mean(u^2)`` on the pre-tanh output (``actor_reg``):
without it the attention actor locked at a bound (full throttle or a standstill) over three seeds.
tau and the network sizes are the paper's.
"""

from sb3_magaddpg.envs import SCENARIOS

STABLE = dict(
    policy="MlpPolicy",
    n_timesteps=480_000,  # agent transitions, as the paper config (about 2000 episodes)
    n_envs=1,
    learning_rate=1e-3,
    buffer_size=200_000,
    batch_size=128,
    gamma=0.99,  # the paper's 0.95 saturates the actors here (docs/algorithms.md)
    tau=0.01,
    train_freq=8,  # env steps (32 agent transitions) ...
    gradient_steps=1,  # ... then one gradient step
    learning_starts=5000,
    noise_type="normal",
    noise_std=0.3,
    actor_reg=1e-3,  # keeps the actor off its tanh bounds (docs/algorithms.md, "Saturation")
)

hyperparams = {env_id: dict(STABLE) for env_id in SCENARIOS}
