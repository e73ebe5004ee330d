"""rl-zoo3 configs (``--conf-file``): one Python module per algorithm (the paper's Table II) and ``stable.py``.

Installed with the package as ``sb3_magaddpg.zoo_configs`` (``pip install .``); ``sb3_magaddpg.zoo.CONFIG_DIR``
finds this folder in a source tree and the installed copy otherwise.
"""
