"""The MADDPG family: MADDPG, Attention-MADDPG and MA-GA-DDPG as SB3 off-policy algorithms."""

from sb3_magaddpg.maddpg.attention_maddpg import MAGADDPG, AttentionConsumer, AttentionMADDPG
from sb3_magaddpg.maddpg.buffers import MultiAgentReplayBuffer, MultiAgentReplayBufferSamples
from sb3_magaddpg.maddpg.maddpg import MADDPG
from sb3_magaddpg.maddpg.policies import AttentionMADDPGPolicy, CentralizedCritic, MADDPGPolicy

__all__ = [
    "MADDPG",
    "MAGADDPG",
    "AttentionConsumer",
    "AttentionMADDPG",
    "AttentionMADDPGPolicy",
    "CentralizedCritic",
    "MADDPGPolicy",
    "MultiAgentReplayBuffer",
    "MultiAgentReplayBufferSamples",
]
