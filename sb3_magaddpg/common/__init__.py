"""Building blocks shared by the algorithms: the ego-attention features extractor."""

from sb3_magaddpg.common.attention import EgoAttentionExtractor

__all__ = ["EgoAttentionExtractor"]
