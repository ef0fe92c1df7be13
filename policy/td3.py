"""TD3 with η-delayed policy updates, in one module.

Twin Delayed Deep Deterministic policy gradient (Fujimoto, van Hoof and Meger,
"Addressing Function Approximation Error in Actor-Critic Methods", ICML 2018; "Fujimoto"
below) as the paper this project follows uses it (Grando et al., "Improving
Generalization in Aerial and Terrestrial Mobile Robots Control Through Delayed Policy
Learning", §III-A and Algorithm 1; "the paper" below). One environment step of
Algorithm 1:

1. act: a uniformly random action for the first ``start_steps`` environment steps,
   afterwards ``a = clip(μ_φ(s) + ε)`` with ε Ornstein–Uhlenbeck noise (the paper) or
   Gaussian noise (Fujimoto);
2. store ``(s, a, r, s', d)`` in the replay buffer β (:mod:`policy.replay`);
3. for each learning step (``gradient_steps`` per environment step, once
   ``learning_starts`` transitions are stored), on a mini-batch of N transitions:

   - target policy smoothing: ``a' = clip(μ_φ'(s') + clip(N(0, σ̃), −c, c))`` within the
     action bounds;
   - clipped double-Q target: ``y = r + γ (1 − d) min(Q_θ1'(s', a'), Q_θ2'(s', a'))``;
   - one gradient step on both critics: MSE (or Huber) of ``Q_θi(s, a)`` against y;
   - on every η-th learning step only (η = ``policy_delay``; the paper compares 2, 4
     and 8): one gradient step on the actor, maximising ``Q_θ1(s, μ_φ(s))``, *then* the
     soft updates ``φ' ← τφ + (1 − τ)φ'`` and ``θi' ← τθi + (1 − τ)θi'`` for i = 1, 2.
     The actor and all three target networks move on learning steps η, 2η, ... and on
     no other. With one learning step per environment step this is the paper's
     ``t % η == 0``.

Units. Networks work in *normalised* action units: the actor's tanh output, in
[−1, 1] per dimension, maps affinely onto the environment's Box bounds, which need not be
symmetric (the paper's forward speed is 0 to 0.25 m/s). The critics see normalised
actions and the replay buffer stores them. Every action noise (exploration σ, target
smoothing σ̃ and its clip c) is therefore a fraction of each dimension's half-range:
Fujimoto's ``policy_noise = 0.2 · max_action`` is ``policy_noise = 0.2`` here.
:meth:`TD3.act` takes and returns environment units.

Timeouts. A time-limit truncation is not a terminal state, so by default its target
bootstraps from s' (Pardo et al., "Time Limits in Reinforcement Learning", ICML 2018).
``terminal_on_timeout=True`` stores it as terminal, as the authors' code did (their
timeout ends the episode with the collision penalty, the paper's Eq. 1 and 2).

Speed (the learning step is what a 2-core CPU spends its time on). The twin critics are
one module whose layers hold both heads' weights stacked, ``(2, in, out)``, so each layer
of both critics is a single ``torch.baddbmm``; the actor's loss reads Q_θ1 with its
weights detached, so its backward pass computes no critic weight gradients. Adam is the
fused implementation; the soft update of all target tensors is one
``torch._foreach_lerp_``; the replay buffer samples into preallocated tensors; nothing
in the loop leaves torch or synchronises with the host except the metrics :meth:`TD3.update`
returns once per call. Most of a learning step is matrix products (about 12 of
256×256×256 for 256-wide networks and batch 256), so the fp32 matmul rate bounds it.

Threads are left to the caller (``torch.set_num_threads`` before training). On the
project's 2-core machine, 256-wide networks and batch 256, an idle machine gave about
240 learning steps/s with one thread and 370 with two; one thread leaves the other core
to a simulator running beside the learner, two oversubscribe it.

Reproducibility. Every random source is a generator of its own, derived from
``TD3Config.seed`` and a stream name (:func:`sitl.seeding.rng_stream`): network
initialisation, replay sampling and target smoothing (torch generators), random actions
and exploration noise (numpy generators). The global torch and numpy generators are
never used. :meth:`TD3.state_dict` captures every piece of state, so a resumed run is
bitwise identical to an uninterrupted one (same machine and thread count: the float
results of the matmul kernels depend on both).
"""

from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass
from itertools import pairwise
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from numpy.typing import ArrayLike, NDArray
from torch import Tensor, nn
from torch.nn import functional

from autopilot.params import check_params, param
from policy.replay import Batch, ReplayBuffer
from sitl.seeding import rng_stream

EXPLORATION_NOISES = ("gaussian", "ou")
LOSSES = ("mse", "huber")


@dataclass(frozen=True)
class TD3Config:
    """Every TD3 hyperparameter. The defaults are those of Fujimoto et al.'s reference code
    (``TD3.py``, ``main.py``); :mod:`policy.presets` has the paper's robots.

    Action noises (``policy_noise``, ``noise_clip``, ``exploration_sigma*``) are in
    normalised action units: fractions of each dimension's half-range (module docstring).
    """

    gamma: float = param(0.99, unit="", min=0.0, max=1.0, doc="Discount factor γ.")
    tau: float = param(
        0.005,
        unit="",
        min=0.0,
        max=1.0,
        doc="Soft target update rate τ: θ' ← τθ + (1 − τ)θ' on every η-th learning step.",
    )
    batch_size: int = param(256, unit="", min=1, doc="Transitions per mini-batch N.")
    buffer_size: int = param(
        1_000_000, unit="", min=1, doc="Replay buffer capacity, in transitions."
    )
    actor_lr: float = param(3e-4, unit="", min=0.0, doc="Adam step size of the actor.")
    critic_lr: float = param(3e-4, unit="", min=0.0, doc="Adam step size of the critics.")
    policy_delay: int = param(
        2,
        unit="learning steps",
        min=1,
        doc="η: the actor and the targets are updated on every η-th learning step.",
    )
    policy_noise: float = param(
        0.2, unit="", min=0.0, doc="Std σ̃ of the target policy smoothing noise."
    )
    noise_clip: float = param(
        0.5, unit="", min=0.0, doc="Clip c of the target policy smoothing noise (±c)."
    )
    exploration_noise: str = param(
        "gaussian", unit="", doc="Exploration noise: 'gaussian' (i.i.d.) or 'ou'."
    )
    exploration_sigma: float = param(
        0.1, unit="", min=0.0, doc="σ of the exploration noise (its initial σ if decaying)."
    )
    exploration_sigma_final: float | None = param(
        None,
        unit="",
        min=0.0,
        doc="σ reached after exploration_sigma_decay_steps (linear); None: constant σ.",
    )
    exploration_sigma_decay_steps: int = param(
        0, unit="env steps", min=0, doc="Length of the linear σ decay."
    )
    ou_theta: float = param(
        0.15,
        unit="1/env step",
        min=0.0,
        max=1.0,
        doc="Mean-reversion rate θ of the Ornstein–Uhlenbeck exploration noise.",
    )
    start_steps: int = param(
        25_000, unit="env steps", min=0, doc="Uniformly random actions for this many steps."
    )
    learning_starts: int = param(
        25_000, unit="transitions", min=0, doc="Learning starts once this many are stored."
    )
    gradient_steps: int = param(
        1, unit="", min=1, doc="Learning steps per environment step (in TD3.learn)."
    )
    hidden_sizes: tuple[int, ...] = param(
        (256, 256), unit="", min=1, doc="Hidden layer widths of actor and critics (ReLU)."
    )
    loss: str = param("mse", unit="", doc="Critic loss: 'mse' or 'huber' (δ = 1).")
    terminal_on_timeout: bool = param(
        False, unit="", doc="Store time-limit truncations as terminal (no bootstrap)."
    )
    seed: int = param(0, unit="", min=0, doc="Seed of every random stream.")
    device: str = param("cpu", unit="", doc="Torch device of networks and replay buffer.")

    def __post_init__(self) -> None:
        check_params(self)
        if self.exploration_noise not in EXPLORATION_NOISES:
            raise ValueError(
                f"exploration_noise {self.exploration_noise!r}: not one of {EXPLORATION_NOISES}"
            )
        if self.loss not in LOSSES:
            raise ValueError(f"loss {self.loss!r}: not one of {LOSSES}")
        if not self.hidden_sizes:
            raise ValueError("hidden_sizes: at least one hidden layer")
        if self.exploration_sigma_final is not None and self.exploration_sigma_decay_steps < 1:
            raise ValueError("exploration_sigma_final needs exploration_sigma_decay_steps >= 1")


# --- Exploration noise ----------------------------------------------------------------


class GaussianNoise:
    """I.i.d. exploration noise ε ~ N(0, σ²) per step and dimension (Fujimoto: σ = 0.1).

    Args:
        action_dim: number of action dimensions.
        rng: the noise's own generator.
    """

    def __init__(self, action_dim: int, rng: np.random.Generator) -> None:
        self.action_dim = action_dim
        self._rng = rng

    def sample(self, n: int, sigma: float) -> NDArray[np.float64]:
        """Noise for ``n`` environments, ``(n, action_dim)``."""
        return sigma * self._rng.standard_normal((n, self.action_dim))

    def reset(self, done: NDArray[np.bool_]) -> None:
        """Episode ends: nothing to forget."""

    def state_dict(self) -> dict[str, Any]:
        return {"rng": self._rng.bit_generator.state}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self._rng.bit_generator.state = state["rng"]


class OrnsteinUhlenbeckNoise:
    """Temporally correlated exploration noise, one process per environment and dimension.

    ``x[k+1] = x[k] − θ x[k] + σ n[k]``, ``n[k] ~ N(0, 1)``: the Euler step, one
    environment step long, of ``dx = −θ x dt + σ dW`` as DDPG (Lillicrap et al., ICLR
    2016: θ = 0.15, σ = 0.2) and the paper's authors use it. Its lag-1 autocorrelation is
    ``1 − θ`` and its stationary standard deviation ``σ / √(θ (2 − θ))`` (1.9 σ for
    θ = 0.15). Each process starts at 0 and returns to 0 when its episode ends.

    Args:
        action_dim: number of action dimensions.
        theta: mean-reversion rate θ [1/env step], in [0, 1].
        rng: the noise's own generator.
    """

    def __init__(self, action_dim: int, theta: float, rng: np.random.Generator) -> None:
        self.action_dim = action_dim
        self.theta = theta
        self._rng = rng
        self._x: NDArray[np.float64] | None = None

    def sample(self, n: int, sigma: float) -> NDArray[np.float64]:
        """Advance the processes of ``n`` environments one step and return them,
        ``(n, action_dim)``. A change of ``n`` starts ``n`` fresh processes at 0."""
        if self._x is None or self._x.shape[0] != n:
            self._x = np.zeros((n, self.action_dim))
        self._x += -self.theta * self._x + sigma * self._rng.standard_normal(self._x.shape)
        return self._x.copy()

    def reset(self, done: NDArray[np.bool_]) -> None:
        """Return the processes of the environments whose episode ended (``done``) to 0."""
        if self._x is not None and self._x.shape[0] == done.shape[0]:
            self._x[done] = 0.0

    def state_dict(self) -> dict[str, Any]:
        return {
            "rng": self._rng.bit_generator.state,
            "x": None if self._x is None else torch.from_numpy(self._x.copy()),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self._rng.bit_generator.state = state["rng"]
        self._x = None if state["x"] is None else state["x"].numpy().copy()


# --- Networks ---------------------------------------------------------------------------


def _init_affine_(weight: Tensor, bias: Tensor, fan_in: int, generator: torch.Generator) -> None:
    """PyTorch's default ``nn.Linear`` initialisation, U(±1/√fan_in) for weight and bias,
    drawn from ``generator``."""
    bound = 1.0 / math.sqrt(fan_in)
    with torch.no_grad():
        weight.uniform_(-bound, bound, generator=generator)
        bias.uniform_(-bound, bound, generator=generator)


class Actor(nn.Module):
    """The deterministic policy μ_φ(s): an MLP with ReLU hidden layers and a tanh output.

    :meth:`forward` returns normalised actions in [−1, 1] per dimension; :meth:`to_env`
    maps them onto the Box ``[action_low, action_high]``, which the module stores as
    buffers so that its ``state_dict`` is a complete exported policy
    (:meth:`from_state_dict` rebuilds it).

    Args:
        obs_dim: observation length.
        action_low, action_high: the environment's action bounds, ``(action_dim,)``.
        hidden_sizes: hidden layer widths.
        generator: source of the initial weights; ``None`` leaves them uninitialised
            (for loading a state dict).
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
    ) -> None:
        super().__init__()
        low = torch.as_tensor(np.asarray(action_low, dtype=np.float32))
        high = torch.as_tensor(np.asarray(action_high, dtype=np.float32))
        self.register_buffer("action_low", low)
        self.register_buffer("action_high", high)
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
        """The actor a :meth:`TD3.actor_state` describes; its sizes are read from the
        weights."""
        keys = [k for k in state if k.startswith("net.") and k.endswith(".weight")]
        weights = [state[k] for k in sorted(keys, key=lambda k: int(k.split(".")[1]))]
        sizes = [w.shape[0] for w in weights[:-1]]
        actor = cls(weights[0].shape[1], state["action_low"], state["action_high"], tuple(sizes))
        actor.load_state_dict(state)
        return actor

    def forward(self, obs: Tensor) -> Tensor:
        """Normalised actions in [−1, 1], ``(B, action_dim)``, for observations ``(B, obs_dim)``."""
        out: Tensor = self.net(obs)
        return out

    def to_env(self, action: Tensor) -> Tensor:
        """Normalised actions → environment units, inside ``[action_low, action_high]``."""
        half_range = 0.5 * (self.action_high - self.action_low)
        centre = 0.5 * (self.action_high + self.action_low)
        return torch.clamp(centre + half_range * action, self.action_low, self.action_high)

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


# --- The agent --------------------------------------------------------------------------


def _stream_seed(seed: int, stream: str) -> int:
    """A 63-bit seed for random stream ``stream`` of run ``seed``."""
    return int(rng_stream(seed, stream).integers(2**63))


def _torch_generator(seed: int, stream: str, device: torch.device) -> torch.Generator:
    """A torch generator for random stream ``stream`` of run ``seed``."""
    return torch.Generator(device).manual_seed(_stream_seed(seed, stream))


class TD3:
    """A TD3 agent with η-delayed policy updates (see the module docstring).

    Args:
        observation_space: a 1-D Box.
        action_space: a 1-D Box with finite bounds, ``low < high`` in every dimension.
        config: hyperparameters; the defaults are Fujimoto's.

    Attributes:
        actor, critic: the online networks μ_φ and (Q_θ1, Q_θ2).
        actor_target, critic_target: their targets φ', (θ1', θ2').
        replay: the replay buffer.
        env_steps: transitions observed (one per environment per :meth:`observe` row).
        learning_steps: critic updates made (mini-batches learned from).
        actor_updates: actor (and target) updates made, ``learning_steps // η``.
    """

    def __init__(
        self,
        observation_space: spaces.Space[Any],
        action_space: spaces.Space[Any],
        config: TD3Config | None = None,
    ) -> None:
        self.config = config = config or TD3Config()
        if not (
            isinstance(observation_space, spaces.Box)
            and isinstance(action_space, spaces.Box)
            and len(observation_space.shape) == len(action_space.shape) == 1
        ):
            raise ValueError(
                f"observation and action spaces must be 1-D Boxes: {observation_space}, "
                f"{action_space}"
            )
        low = np.asarray(action_space.low, dtype=np.float64)
        high = np.asarray(action_space.high, dtype=np.float64)
        if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high)) and np.all(low < high)):
            raise ValueError(f"action bounds must be finite with low < high: {low}, {high}")
        self.observation_space = observation_space
        self.action_space = action_space
        self.obs_dim = observation_space.shape[0]
        self.action_dim = action_space.shape[0]
        self.device = torch.device(config.device)

        init = _torch_generator(config.seed, "td3.init", torch.device("cpu"))
        self.actor = Actor(self.obs_dim, low, high, config.hidden_sizes, init).to(self.device)
        self.critic = TwinCritic(self.obs_dim, self.action_dim, config.hidden_sizes, init)
        self.critic.to(self.device)
        self.actor_target = copy.deepcopy(self.actor).requires_grad_(False)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.actor_optimizer = torch.optim.Adam(
            self.actor.parameters(), lr=config.actor_lr, fused=True
        )
        self.critic_optimizer = torch.optim.Adam(
            self.critic.parameters(), lr=config.critic_lr, fused=True
        )
        self._online: list[Tensor] = [*self.actor.parameters(), *self.critic.parameters()]
        self._targets: list[Tensor] = [
            *self.actor_target.parameters(),
            *self.critic_target.parameters(),
        ]
        self._loss = functional.mse_loss if config.loss == "mse" else functional.huber_loss

        self.replay = ReplayBuffer(
            config.buffer_size,
            self.obs_dim,
            self.action_dim,
            config.batch_size,
            seed=_stream_seed(config.seed, "td3.replay"),
            device=self.device,
        )
        self._smoothing = _torch_generator(config.seed, "td3.smoothing", self.device)
        self._random_actions = rng_stream(config.seed, "td3.random_actions")
        noise_rng = rng_stream(config.seed, "td3.exploration_noise")
        self.noise: GaussianNoise | OrnsteinUhlenbeckNoise = (
            GaussianNoise(self.action_dim, noise_rng)
            if config.exploration_noise == "gaussian"
            else OrnsteinUhlenbeckNoise(self.action_dim, config.ou_theta, noise_rng)
        )
        self.env_steps = 0
        self.learning_steps = 0
        self.actor_updates = 0

    # --- Acting -------------------------------------------------------------------------

    @property
    def exploration_sigma(self) -> float:
        """The exploration noise's σ now (after the linear decay, if configured)."""
        c = self.config
        if c.exploration_sigma_final is None:
            return c.exploration_sigma
        done = min(1.0, self.env_steps / c.exploration_sigma_decay_steps)
        return c.exploration_sigma + done * (c.exploration_sigma_final - c.exploration_sigma)

    def act(self, obs: ArrayLike, explore: bool) -> NDArray[np.float32]:
        """Actions in environment units for one observation ``(obs_dim,)`` or a batch
        ``(n, obs_dim)`` (one row per environment); same leading shape out.

        With ``explore``: uniformly random within the bounds while fewer than
        ``start_steps`` transitions have been observed, afterwards μ(s) plus the
        exploration noise, clipped to the bounds. Without: μ(s).
        """
        obs_array = np.asarray(obs, dtype=np.float32)
        batch = obs_array.reshape(-1, self.obs_dim)
        n = batch.shape[0]
        if explore and self.env_steps < self.config.start_steps:
            action = torch.from_numpy(self._random_actions.uniform(-1.0, 1.0, (n, self.action_dim)))
        else:
            with torch.no_grad():
                action = self.actor(torch.from_numpy(batch).to(self.device)).cpu().double()
            if explore:
                noise = torch.from_numpy(self.noise.sample(n, self.exploration_sigma))
                action = torch.clamp(action + noise, -1.0, 1.0)
        with torch.no_grad():
            env_action = self.actor.to_env(action.float().to(self.device)).cpu().numpy()
        return env_action.reshape(*obs_array.shape[:-1], self.action_dim)

    def observe(
        self,
        obs: ArrayLike,
        action: ArrayLike,
        reward: ArrayLike,
        next_obs: ArrayLike,
        terminated: ArrayLike,
        truncated: ArrayLike,
    ) -> None:
        """Store transitions ``(s, a, r, s', d)``, one or a batch (one row per environment).

        ``action`` is in environment units, as :meth:`act` returned it. ``next_obs`` must
        be the observation the step reached, also for a finished episode (a vector env's
        final observation, not the reset one). ``d`` is ``terminated``, or ``terminated or
        truncated`` with ``terminal_on_timeout``. An episode end also resets that
        environment's exploration noise.
        """
        term = np.asarray(terminated, dtype=bool).reshape(-1)
        trunc = np.asarray(truncated, dtype=bool).reshape(-1)
        done = (term | trunc) if self.config.terminal_on_timeout else term
        env_action = torch.as_tensor(
            np.asarray(action, dtype=np.float32).reshape(-1, self.action_dim), device=self.device
        )
        with torch.no_grad():
            normalised = self.actor.from_env(env_action).cpu().numpy()
        self.replay.add(
            np.asarray(obs, dtype=np.float32).reshape(-1, self.obs_dim),
            normalised,
            np.asarray(reward, dtype=np.float32).reshape(-1),
            np.asarray(next_obs, dtype=np.float32).reshape(-1, self.obs_dim),
            done,
        )
        self.noise.reset(term | trunc)
        self.env_steps += term.shape[0]

    # --- Learning -----------------------------------------------------------------------

    @torch.no_grad()
    def target_actions(self, next_obs: Tensor) -> Tensor:
        """Target policy smoothing (Fujimoto §5.3): ``clip(μ_φ'(s') + clip(ε, −c, c), −1, 1)``
        with ``ε ~ N(0, σ̃²)``, in normalised units, ``(B, action_dim)``."""
        noise = torch.randn(
            next_obs.shape[0], self.action_dim, generator=self._smoothing, device=self.device
        )
        noise = noise.mul_(self.config.policy_noise).clamp_(
            -self.config.noise_clip, self.config.noise_clip
        )
        return (self.actor_target(next_obs) + noise).clamp_(-1.0, 1.0)

    @torch.no_grad()
    def td_target(self, rewards: Tensor, next_obs: Tensor, dones: Tensor) -> Tensor:
        """The clipped double-Q target ``y = r + γ (1 − d) min_i Q_θi'(s', a')``, ``(B,)``."""
        next_actions = self.target_actions(next_obs)
        next_q = self.critic_target(torch.cat((next_obs, next_actions), dim=1)).amin(dim=0)
        return rewards + self.config.gamma * (1.0 - dones) * next_q

    def _update_critics(self, batch: Batch) -> Tensor:
        """One gradient step on both critics; returns the loss (summed over the two)."""
        target = self.td_target(batch.rewards, batch.next_obs, batch.dones)
        q = self.critic(torch.cat((batch.obs, batch.actions), dim=1))
        loss = 2.0 * self._loss(q, target.expand_as(q))  # Σ_i mean_batch ℓ(Q_θi, y)
        self.critic_optimizer.zero_grad()
        loss.backward()
        self.critic_optimizer.step()
        return loss.detach()

    def _update_actor(self, obs: Tensor) -> Tensor:
        """One gradient step on the actor, maximising Q_θ1(s, μ_φ(s)); returns its loss."""
        q1 = self.critic.q1_frozen(torch.cat((obs, self.actor(obs)), dim=1))
        loss = -q1.mean()
        self.actor_optimizer.zero_grad()
        loss.backward()
        self.actor_optimizer.step()
        return loss.detach()

    def _update_targets(self) -> None:
        """Soft update of the target actor and both target critics: θ' ← θ' + τ (θ − θ')."""
        torch._foreach_lerp_(self._targets, self._online, self.config.tau)

    def update(self, n: int = 1) -> dict[str, float]:
        """Make ``n`` learning steps, each on a fresh mini-batch from the replay buffer.

        Every step updates the critics; every η-th (counted over the agent's life, in
        :attr:`learning_steps`) then updates the actor and, after it, the three target
        networks.

        Returns:
            ``critic_loss`` of the last step and, if this call updated the actor,
            ``actor_loss`` of its last actor update (−mean Q_θ1(s, μ(s))).
        """
        critic_loss: Tensor | None = None
        actor_loss: Tensor | None = None
        for _ in range(n):
            batch = self.replay.sample()
            critic_loss = self._update_critics(batch)
            self.learning_steps += 1
            if self.learning_steps % self.config.policy_delay == 0:
                actor_loss = self._update_actor(batch.obs)
                self._update_targets()
                self.actor_updates += 1
        metrics: dict[str, float] = {}
        if critic_loss is not None:
            metrics["critic_loss"] = float(critic_loss)
        if actor_loss is not None:
            metrics["actor_loss"] = float(actor_loss)
        return metrics

    def learn(
        self, env: gym.Env[Any, Any], total_steps: int, *, seed: int | None = None
    ) -> list[float]:
        """Algorithm 1 on one Gymnasium environment for ``total_steps`` environment steps.

        Resets ``env`` (with ``seed``), then acts, observes and, once ``learning_starts``
        transitions are stored, makes ``gradient_steps`` learning steps per environment
        step. An episode still running at the end is abandoned.

        Returns:
            The undiscounted return of every episode that ended.
        """
        obs, _ = env.reset(seed=seed)
        returns: list[float] = []
        episode_return = 0.0
        for _ in range(total_steps):
            action = self.act(obs, explore=True)
            next_obs, reward, terminated, truncated, _ = env.step(action)
            self.observe(obs, action, float(reward), next_obs, terminated, truncated)
            episode_return += float(reward)
            if self.env_steps >= self.config.learning_starts:
                self.update(self.config.gradient_steps)
            if terminated or truncated:
                returns.append(episode_return)
                episode_return = 0.0
                obs, _ = env.reset()
            else:
                obs = next_obs
        return returns

    # --- Saving and resuming ------------------------------------------------------------

    def state_dict(self) -> dict[str, Any]:
        """A snapshot of everything a bitwise resume needs: networks, targets, optimisers,
        replay buffer, exploration noise, every generator and the counters. Independent of
        later training; loadable with ``torch.load(weights_only=True)``."""
        return copy.deepcopy(
            {
                "config": dataclasses.asdict(self.config),
                "actor": self.actor.state_dict(),
                "critic": self.critic.state_dict(),
                "actor_target": self.actor_target.state_dict(),
                "critic_target": self.critic_target.state_dict(),
                "actor_optimizer": self.actor_optimizer.state_dict(),
                "critic_optimizer": self.critic_optimizer.state_dict(),
                "replay": self.replay.state_dict(),
                "noise": self.noise.state_dict(),
                "smoothing_generator": self._smoothing.get_state(),
                "random_actions_rng": self._random_actions.bit_generator.state,
                "env_steps": self.env_steps,
                "learning_steps": self.learning_steps,
                "actor_updates": self.actor_updates,
            }
        )

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Resume from a :meth:`state_dict` of an agent with the same configuration."""
        saved = state["config"]
        mine = dataclasses.asdict(self.config)
        differing = sorted(k for k in mine if saved.get(k) != mine[k])
        if differing:
            raise ValueError(f"state saved with a different configuration: {differing}")
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        self.actor_target.load_state_dict(state["actor_target"])
        self.critic_target.load_state_dict(state["critic_target"])
        self.actor_optimizer.load_state_dict(state["actor_optimizer"])
        self.critic_optimizer.load_state_dict(state["critic_optimizer"])
        self.replay.load_state_dict(state["replay"])
        self.noise.load_state_dict(state["noise"])
        self._smoothing.set_state(state["smoothing_generator"])
        self._random_actions.bit_generator.state = state["random_actions_rng"]
        self.env_steps = state["env_steps"]
        self.learning_steps = state["learning_steps"]
        self.actor_updates = state["actor_updates"]

    def actor_state(self) -> dict[str, Tensor]:
        """The actor alone, for deployment: weights and action bounds (a copy).
        ``Actor.from_state_dict`` rebuilds it; ``actor.to_env(actor(obs))`` acts."""
        return copy.deepcopy(self.actor.state_dict())
