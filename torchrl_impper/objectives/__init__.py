"""Objectives: the loss wrapper that applies the replay correction and writes |td| back."""

from torchrl_impper.objectives.loss import ImpPERLoss
from torchrl_impper.objectives.weights import ImpPERWeights, effective_sample_size, impper_weights

__all__ = ["ImpPERLoss", "ImpPERWeights", "effective_sample_size", "impper_weights"]
