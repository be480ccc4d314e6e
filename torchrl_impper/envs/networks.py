"""The Q-network each ``env.kind``'s observations take (:attr:`EnvKind.q_network
<torchrl_impper.envs.make.EnvKind>`); each builder is called as
``builder(env, observation_key, num_actions, hidden)``.

* ``classic`` (and ``mujoco``): an MLP of ``hidden`` layers (``algo.hidden``);
* ``atari``: the Nature-DQN network (TorchRL ``ConvNet`` with 32/64/64 filters, kernels 8/4/3,
  strides 4/2/1, then a 512-unit ``MLP``);
* ``minatar``: Young & Tian's (2019) network: one 3x3 convolution with 16 filters, stride 1, no
  padding, ReLU, flattened (16 x 8 x 8 = 1024), a 128-unit ReLU layer, a linear layer to the actions;
* ``cliffwalk``: Schaul et al.'s (2016, appendix B.1) linear Q on the one-hot state, one weight
  vector and bias per action, parameters drawn from N(0, 0.1^2).
"""

from __future__ import annotations

import torch
from torch import nn
from torchrl.envs import EnvBase
from torchrl.modules import MLP, ConvNet


def _conv_q_network(cnn: ConvNet, image_shape: torch.Size, hidden: int, num_actions: int) -> nn.Module:
    """``cnn`` (flattened), then one ReLU layer of ``hidden`` units and a linear layer to the actions."""
    with torch.no_grad():
        features = cnn(torch.zeros(1, *image_shape)).shape[-1]
    head = MLP(in_features=features, out_features=num_actions, num_cells=[hidden], activation_class=nn.ReLU)
    return nn.Sequential(cnn, head)


def mlp_q_network(env: EnvBase, key: str, num_actions: int, hidden: list[int]) -> nn.Module:
    return MLP(out_features=num_actions, num_cells=list(hidden), activation_class=nn.ReLU)


def nature_q_network(env: EnvBase, key: str, num_actions: int, hidden: list[int]) -> nn.Module:
    cnn = ConvNet(activation_class=nn.ReLU, num_cells=[32, 64, 64], kernel_sizes=[8, 4, 3], strides=[4, 2, 1])
    return _conv_q_network(cnn, torch.Size([4, 84, 84]), 512, num_actions)


def minatar_q_network(env: EnvBase, key: str, num_actions: int, hidden: list[int]) -> nn.Module:
    cnn = ConvNet(activation_class=nn.ReLU, num_cells=[16], kernel_sizes=[3], strides=[1])
    image_shape = env.observation_spec[key].shape[-3:]  # [C, 10, 10]
    return _conv_q_network(cnn, image_shape, 128, num_actions)


def linear_q_network(env: EnvBase, key: str, num_actions: int, hidden: list[int]) -> nn.Module:
    layer = nn.Linear(env.observation_spec[key].shape[-1], num_actions)
    for parameter in layer.parameters():
        nn.init.normal_(parameter, mean=0.0, std=0.1)
    return layer
