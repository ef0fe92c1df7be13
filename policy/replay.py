"""Experience replay: a preallocated ring of transitions with seeded, vectorised sampling.

The replay buffer β of the paper's Algorithm 1 (Fujimoto et al., "Addressing Function
Approximation Error in Actor-Critic Methods", ICML 2018, §6). A transition is one row of
a single float32 tensor allocated up front (``capacity`` rows), its fields side by side:
``[s | a | r | s' | d]``. Adding a transition, or a batch of them from a vector env,
writes at most two row slices, and once the ring is full the oldest rows are overwritten,
so the buffer always holds the newest ``capacity`` transitions. A mini-batch is drawn
uniformly, with replacement, from the filled rows by a single ``torch.randint`` call on
the buffer's own generator and gathered by a single ``torch.index_select`` into a rows
tensor that is also allocated once (or that the caller passes: a batched learner gathers
K agents' mini-batches into one ``(K, B, width)`` tensor). The fields of a batch are
column views of its rows, so ``[s, a]``, the critic's input, is a view too: the learning
step allocates nothing here and never leaves torch.

Rows store what TD3's update needs and nothing else: the observation, the action in the
actor's normalised units ([-1, 1] per dimension), the reward, the next observation and
``done``, the flag that stops bootstrapping (1.0 where the episode *terminated*; a
time-limit truncation is stored as 0.0 unless it is to be treated as terminal, see
:attr:`policy.td3.TD3Config.terminal_on_timeout`).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import torch
from numpy.typing import ArrayLike, NDArray
from torch import Tensor


class Batch(NamedTuple):
    """A mini-batch of ``B`` transitions (float32 tensors on the buffer's device; column
    views of the batch's rows, so not contiguous).

    Attributes:
        obs: observations s, ``(B, obs_dim)``.
        actions: actions a in normalised units, ``(B, action_dim)``.
        rewards: rewards r, ``(B,)``.
        next_obs: next observations s', ``(B, obs_dim)``.
        dones: 1.0 where the target must not bootstrap from s', else 0.0, ``(B,)``.
    """

    obs: Tensor
    actions: Tensor
    rewards: Tensor
    next_obs: Tensor
    dones: Tensor


class ReplayBuffer:
    """A fixed-capacity ring buffer of transitions.

    Args:
        capacity: number of transitions kept; the oldest are overwritten first.
        obs_dim: length of an observation vector.
        action_dim: length of an action vector.
        batch_size: transitions per :meth:`sample` (the batch tensors are preallocated).
        seed: seed of the sampling generator; the same seed and the same additions give
            the same batches.
        device: where the storage and the batches live.
    """

    def __init__(
        self,
        capacity: int,
        obs_dim: int,
        action_dim: int,
        batch_size: int,
        *,
        seed: int,
        device: str | torch.device = "cpu",
    ) -> None:
        if capacity < 1 or obs_dim < 1 or action_dim < 1 or batch_size < 1:
            raise ValueError("capacity, obs_dim, action_dim and batch_size must be positive")
        self.capacity = capacity
        self.batch_size = batch_size
        self.obs_dim = obs_dim
        self.action_dim = action_dim
        self.device = torch.device(device)
        self.width = 2 * obs_dim + action_dim + 2
        """Floats per row: ``[s | a | r | s' | d]``."""
        self._rows = torch.zeros(capacity, self.width, device=self.device)
        self._storage = self.split(self._rows)
        self._batch_rows = self._rows.new_empty((batch_size, self.width))
        self._indices = torch.empty(batch_size, dtype=torch.long, device=self.device)
        self._generator = torch.Generator(self.device).manual_seed(seed)
        self._pos = 0
        self._size = 0

    def split(self, rows: Tensor) -> Batch:
        """The fields of ``rows`` ``(..., width)`` as column views (leading dims kept;
        ``rewards`` and ``dones`` lose the last one)."""
        o, a = self.obs_dim, self.action_dim
        return Batch(
            obs=rows[..., :o],
            actions=rows[..., o : o + a],
            rewards=rows[..., o + a],
            next_obs=rows[..., o + a + 1 : 2 * o + a + 1],
            dones=rows[..., 2 * o + a + 1],
        )

    def __len__(self) -> int:
        """Number of transitions stored (at most ``capacity``)."""
        return self._size

    def add(
        self,
        obs: ArrayLike,
        actions: ArrayLike,
        rewards: ArrayLike,
        next_obs: ArrayLike,
        dones: ArrayLike,
    ) -> None:
        """Store one transition, or ``n`` of them given with a leading batch dimension.

        Args:
            obs: ``(obs_dim,)`` or ``(n, obs_dim)``.
            actions: normalised actions, ``(action_dim,)`` or ``(n, action_dim)``.
            rewards: scalar or ``(n,)``.
            next_obs: like ``obs``.
            dones: no-bootstrap flags (bool or 0/1), scalar or ``(n,)``.
        """
        columns = [
            _rows(obs, (self.obs_dim,)),
            _rows(actions, (self.action_dim,)),
            _rows(rewards, ())[:, None],
            _rows(next_obs, (self.obs_dim,)),
            _rows(dones, ())[:, None],
        ]
        n = columns[0].shape[0]
        if any(c.shape[0] != n for c in columns):
            raise ValueError(f"fields have different batch sizes: {[c.shape[0] for c in columns]}")
        values = torch.from_numpy(np.concatenate(columns, axis=1)).to(self.device)
        if n > self.capacity:  # only the newest `capacity` would survive anyway
            values = values[n - self.capacity :]
            self._pos = (self._pos + n - self.capacity) % self.capacity
            n = self.capacity
        first = min(n, self.capacity - self._pos)  # rows up to the end of the ring
        self._rows[self._pos : self._pos + first] = values[:first]
        if first < n:
            self._rows[: n - first] = values[first:]
        self._pos = (self._pos + n) % self.capacity
        self._size = min(self._size + n, self.capacity)

    def sample(self, out: Tensor | None = None) -> Batch:
        """Draw ``batch_size`` transitions uniformly, with replacement, from the filled rows.

        Args:
            out: where to gather the rows, ``(batch_size, width)`` on the buffer's device
                (a view is fine); by default the buffer's own preallocated rows.

        Returns:
            The fields, views of ``out``: overwritten by the next call into the same
            ``out``, so use (or clone) them before sampling again.
        """
        if self._size == 0:
            raise RuntimeError("cannot sample from an empty replay buffer")
        rows = self._batch_rows if out is None else out
        torch.randint(self._size, (self.batch_size,), generator=self._generator, out=self._indices)
        torch.index_select(self._rows, 0, self._indices, out=rows)
        return self.split(rows)

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to resume exactly: the filled rows, the ring position and the
        sampling generator's state (loadable with ``torch.load(weights_only=True)``)."""
        return {
            "capacity": self.capacity,
            "pos": self._pos,
            "size": self._size,
            "storage": {
                name: t[: self._size].clone() for name, t in self._storage._asdict().items()
            },
            "generator": self._generator.get_state(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a :meth:`state_dict` taken from a buffer of the same shape."""
        if state["capacity"] != self.capacity:
            raise ValueError(f"capacity {state['capacity']} saved, {self.capacity} here")
        size = state["size"]
        for name, store in self._storage._asdict().items():
            saved = state["storage"][name]
            if saved.shape[1:] != store.shape[1:]:
                raise ValueError(
                    f"{name}: shape {tuple(saved.shape)} saved, rows of "
                    f"{tuple(store.shape[1:])} here"
                )
            store[:size] = saved
        self._rows[size:] = 0.0
        self._pos = state["pos"]
        self._size = size
        self._generator.set_state(state["generator"])


def _rows(values: ArrayLike, row_shape: tuple[int, ...]) -> NDArray[np.float32]:
    """``values`` as a float32 array of rows of ``row_shape``, adding the batch dimension to a
    single row."""
    array = np.asarray(values, dtype=np.float32)
    if array.shape == row_shape:
        return array[np.newaxis]
    if array.ndim != len(row_shape) + 1 or array.shape[1:] != row_shape:
        raise ValueError(f"expected shape {row_shape} or (n, *{row_shape}), got {array.shape}")
    return array
