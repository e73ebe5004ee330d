"""Attention-MADDPG hyperparameters for ``train_cli.py --algo attention_maddpg``: the paper's Table II, keyed by env id.

``zoo_configs/stable.py`` is the alternative that trains (docs/algorithms.md, docs/results.md).
"""

from sb3_magaddpg.envs import SCENARIOS
from sb3_magaddpg.maddpg.table_ii import TABLE_II

hyperparams = {env_id: dict(TABLE_II) for env_id in SCENARIOS}
