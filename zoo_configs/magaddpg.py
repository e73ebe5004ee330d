"""MA-GA-DDPG hyperparameters for ``train_cli.py --algo magaddpg``: the paper's Table II, keyed by env id.

MA-GA-DDPG trains with the safety inspector (``make_vec_env(..., safety=True)``, set by ``sb3_magaddpg.zoo``).
``zoo_configs/stable.py`` is the alternative that trains (docs/algorithms.md, docs/results.md).
"""

from sb3_magaddpg.envs import SCENARIOS
from sb3_magaddpg.maddpg.table_ii import TABLE_II

# the paper's Algorithm 3 as written: the inspector in every training episode, no penalty on its corrections
# (the class defaults, from the pilots of docs/algorithms.md, fade it out and penalise them)
hyperparams = {env_id: dict(TABLE_II, inspector_schedule="always", correction_penalty=0.0) for env_id in SCENARIOS}
