"""TD3's networks: the actor μ_φ and the twin critics (Q_θ1, Q_θ2), initialised from a seed.

Both are MLPs with ReLU hidden layers of ``TD3Config.hidden_sizes``, initialised as
PyTorch's ``nn.Linear`` is but from the agent's own generator. The actor ends in a tanh
(normalised actions, :mod:`policy.td3.config`) and carries the action bounds, so that its
state dict is a complete exported policy. The critics' layers stack both heads' weights,
``(2, in, out)``, so that one batched matmul evaluates both; they share no parameters, so
their gradients are exactly those of two separate critics, as autograd computes them in
:mod:`policy.td3.reference`. The fused learning step (:mod:`policy.td3.fused_step`) reads
and writes these parameters as views of its own stacked storage.
"""

from __future__ import annotations

import math
from itertools import pairwise

import numpy as np
import torch
from numpy.typing import ArrayLike
from torch import Tensor, nn


def _init_affine_(weight: Tensor, bias: Tensor, fan_in: int, generator: torch.Generator) -> None:
    """PyTorch's default ``nn.Linear`` initialisation, U(±1/√fan_in) for weight and bias,
    drawn from ``generator``."""
    bound = 1.0 / math.sqrt(fan_in)
    with torch.no_grad():
        weight.uniform_(-bound, bound, generator=generator)
        bias.uniform_(-bound, bound, generator=generator)


class Actor(nn.Module):
    """The deterministic policy μ_φ(s): an MLP with ReLU hidden layers and a tanh output.

    :meth:`forward` returns normalised actions, ``output_range · tanh`` per dimension: in
    [−1, 1] by default; an actor whose output spans more than the bounds (the authors'
    terrestrial one, ``TD3Config.actor_output_range``) is clipped to them when it acts
    (:meth:`to_env`). :meth:`to_env` maps normalised actions onto the Box ``[action_low,
    action_high]``, which the module stores as buffers (with the output range, when it is
    not 1) so that its ``state_dict`` is a complete exported policy
    (:meth:`from_state_dict` rebuilds it).

    Args:
        obs_dim: observation length.
        action_low, action_high: the environment's action bounds, ``(action_dim,)``.
        hidden_sizes: hidden layer widths.
        generator: source of the initial weights; ``None`` leaves them uninitialised
            (for loading a state dict).
        output_range: the tanh output's factor, at least 1.
    """

    action_low: Tensor
    action_high: Tensor

    def __init__(
        self,
        obs_dim: int,
        action_low: ArrayLike,
        action_high: ArrayLike,
        hidden_sizes: tuple[int, ...],
        generator: torch.Generator | None = None,
        output_range: float = 1.0,
    ) -> None:
        super().__init__()
        if not output_range >= 1.0:
            raise ValueError(f"output_range {output_range} must be at least 1")
        low = torch.as_tensor(np.asarray(action_low, dtype=np.float32))
        high = torch.as_tensor(np.asarray(action_high, dtype=np.float32))
        self.register_buffer("action_low", low)
        self.register_buffer("action_high", high)
        self.output_range = float(output_range)
        if self.output_range != 1.0:
            self.register_buffer("output_range_factor", torch.tensor(self.output_range))
        sizes = (obs_dim, *hidden_sizes, low.shape[0])
        layers: list[nn.Module] = []
        for fan_in, fan_out in pairwise(sizes):
            linear = nn.Linear(fan_in, fan_out, device="meta").to_empty(device="cpu")
            if generator is not None:
                _init_affine_(linear.weight, linear.bias, fan_in, generator)
            layers += [linear, nn.ReLU()]
        layers[-1] = nn.Tanh()
        self.net = nn.Sequential(*layers)

    @classmethod
    def from_state_dict(cls, state: dict[str, Tensor]) -> Actor:
        """The actor a :meth:`policy.td3.TD3.actor_state` describes; its sizes are read from the
        weights."""
        keys = [k for k in state if k.startswith("net.") and k.endswith(".weight")]
        weights = [state[k] for k in sorted(keys, key=lambda k: int(k.split(".")[1]))]
        # Checked before the modules are built: torch would build a layer of zero width.
        if not weights or any(w.dim() != 2 or 0 in w.shape for w in weights):
            raise ValueError("the actor's layers must be weight matrices with no empty side")
        action_dim = weights[-1].shape[0]
        for name in ("action_low", "action_high"):
            bound = state[name]
            if not isinstance(bound, Tensor) or bound.shape != (action_dim,):
                raise ValueError(f"{name} must hold {action_dim} values, one per action")
        sizes = [w.shape[0] for w in weights[:-1]]
        factor = state.get("output_range_factor")
        output_range = 1.0 if factor is None else float(factor)
        actor = cls(
            weights[0].shape[1],
            state["action_low"],
            state["action_high"],
            tuple(sizes),
            output_range=output_range,
        )
        actor.load_state_dict(state)
        return actor

    def forward(self, obs: Tensor) -> Tensor:
        """Normalised actions, ``output_range · tanh`` (in [−1, 1] for the default range),
        ``(B, action_dim)``, for observations ``(B, obs_dim)``."""
        out: Tensor = self.net(obs)
        if self.output_range != 1.0:
            out = out * self.output_range
        return out

    def to_env(self, action: Tensor, clip: bool = True) -> Tensor:
        """Normalised actions → environment units, clipped to ``[action_low, action_high]``
        (unless ``clip`` is false: the authors' test adds its noise to the unclipped
        output of a wide actor)."""
        half_range = 0.5 * (self.action_high - self.action_low)
        centre = 0.5 * (self.action_high + self.action_low)
        env_action = centre + half_range * action
        return torch.clamp(env_action, self.action_low, self.action_high) if clip else env_action

    def from_env(self, action: Tensor) -> Tensor:
        """Environment units → normalised actions (the inverse of :meth:`to_env` inside the
        bounds)."""
        half_range = 0.5 * (self.action_high - self.action_low)
        centre = 0.5 * (self.action_high + self.action_low)
        return (action - centre) / half_range


class EnsembleLinear(nn.Module):
    """``members`` independent affine maps ``y_e = x_e W_e + b_e`` in one batched matmul.

    Input ``(members, B, in)`` (or ``(B, in)``, shared by all members), output
    ``(members, B, out)``. Each member is initialised like ``nn.Linear``.
    """

    def __init__(self, members: int, fan_in: int, fan_out: int, generator: torch.Generator) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.empty(members, fan_in, fan_out))
        self.bias = nn.Parameter(torch.empty(members, 1, fan_out))
        _init_affine_(self.weight, self.bias, fan_in, generator)

    def forward(self, x: Tensor) -> Tensor:
        if x.dim() == 2:
            x = x.expand(self.weight.shape[0], *x.shape)
        return torch.baddbmm(self.bias, x, self.weight)


class TwinCritic(nn.Module):
    """The critics Q_θ1 and Q_θ2 of clipped double Q-learning (Fujimoto §4.2), fused.

    Two MLPs of the same shape on the concatenation ``[s, a]`` (normalised a), with ReLU
    hidden layers; layer by layer their weights are stacked into an :class:`EnsembleLinear`
    so that one batched matmul evaluates both. They share no parameters and their losses
    add, so their gradients (and their Adam updates, which are element-wise) are exactly
    those of two separate critics.
    """

    def __init__(
        self,
        obs_dim: int,
        action_dim: int,
        hidden_sizes: tuple[int, ...],
        generator: torch.Generator,
    ) -> None:
        super().__init__()
        sizes = (obs_dim + action_dim, *hidden_sizes, 1)
        self.layers = nn.ModuleList(
            EnsembleLinear(2, fan_in, fan_out, generator) for fan_in, fan_out in pairwise(sizes)
        )

    def forward(self, obs_action: Tensor) -> Tensor:
        """``[Q_θ1, Q_θ2]`` of ``obs_action`` ``(B, obs_dim + action_dim)``, shape ``(2, B)``."""
        x = obs_action
        for i, layer in enumerate(self.layers):
            x = layer(x)
            if i < len(self.layers) - 1:
                x = x.relu_()  # in place: the matmul's backward does not need its output
        return x.squeeze(-1)

    def q1_frozen(self, obs_action: Tensor) -> Tensor:
        """Q_θ1 ``(B,)`` with θ1 held constant: gradients reach ``obs_action`` only.

        The actor's loss (Fujimoto Algorithm 1: ∇_a Q_θ1(s, a)|_{a=μ(s)} ∇_φ μ_φ(s)) needs
        no gradient of the critic's weights; detaching them skips that work.
        """
        x = obs_action
        for i, layer in enumerate(self.layers):
            assert isinstance(layer, EnsembleLinear)
            x = torch.addmm(layer.bias[0].detach(), x, layer.weight[0].detach())
            if i < len(self.layers) - 1:
                x = x.relu_()
        return x.squeeze(-1)
