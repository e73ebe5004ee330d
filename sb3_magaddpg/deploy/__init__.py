"""Real-time execution (paper section V-E): each CAV's policy in its own process, messages over DDS.

- :mod:`~sb3_magaddpg.deploy.onnx_actor`: the shared actor and its attention as an ONNX model (``export``);
- :mod:`~sb3_magaddpg.deploy.transport`: the DDS bus (Cyclone DDS on the loopback interface);
- :mod:`~sb3_magaddpg.deploy.perception`: what the simulator sends each CAV (its observation, its perceived scene);
- :mod:`~sb3_magaddpg.deploy.decision`: one CAV's part of Algorithms 1 and 2 (the safety package's functions);
- :mod:`~sb3_magaddpg.deploy.vehicle`: a CAV's process;
- :mod:`~sb3_magaddpg.deploy.simulator`: the processes and the real-time cycles of the simulator;
- :mod:`~sb3_magaddpg.deploy.report`: latencies, deadline misses, missing messages;
- :mod:`~sb3_magaddpg.deploy.cli`: ``train_cli.py export`` and ``train_cli.py deploy``. See docs/deployment.md.
"""
