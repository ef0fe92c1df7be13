"""The replay ring: newest transitions kept, uniform seeded sampling, exact state round trip."""

from __future__ import annotations

import io

import numpy as np
import pytest
import torch

from policy.replay import ReplayBuffer

OBS, ACT = 4, 2


def transitions(first: int, n: int) -> tuple[np.ndarray, ...]:
    """n transitions whose every field encodes its index ``first + i``."""
    i = np.arange(first, first + n, dtype=np.float32)
    return (
        np.repeat(i[:, None], OBS, axis=1),
        np.repeat(-i[:, None], ACT, axis=1),
        i * 10.0,
        np.repeat(i[:, None] + 0.5, OBS, axis=1),
        (i % 2 == 0),
    )


def stored_indices(buffer: ReplayBuffer) -> list[int]:
    """The transition indices in the filled rows, checking every field agrees."""
    s = buffer.state_dict()["storage"]
    idx = s["obs"][:, 0]
    assert torch.equal(s["obs"], idx[:, None].expand(-1, OBS))
    assert torch.equal(s["actions"], -idx[:, None].expand(-1, ACT))
    assert torch.equal(s["rewards"], idx * 10.0)
    assert torch.equal(s["next_obs"], idx[:, None].expand(-1, OBS) + 0.5)
    assert torch.equal(s["dones"], (idx % 2 == 0).float())
    return sorted(int(v) for v in idx)


def test_single_adds_wrap_around_and_keep_the_newest_capacity() -> None:
    buffer = ReplayBuffer(5, OBS, ACT, batch_size=8, seed=0)
    for k in range(7):
        buffer.add(*(field[0] for field in transitions(k, 1)))
        assert len(buffer) == min(k + 1, 5)
    assert stored_indices(buffer) == [2, 3, 4, 5, 6]


@pytest.mark.parametrize("chunks", [[3, 4, 2], [7], [12], [1, 11], [4, 4, 4, 4]])
def test_batched_adds_across_the_ring_end_keep_the_newest_capacity(chunks: list[int]) -> None:
    buffer = ReplayBuffer(5, OBS, ACT, batch_size=8, seed=0)
    first = 0
    for n in chunks:
        buffer.add(*transitions(first, n))
        first += n
    assert len(buffer) == min(first, 5)
    assert stored_indices(buffer) == list(range(max(0, first - 5), first))


def test_a_batch_add_stores_exactly_what_single_adds_store() -> None:
    one_by_one = ReplayBuffer(6, OBS, ACT, batch_size=8, seed=0)
    batched = ReplayBuffer(6, OBS, ACT, batch_size=8, seed=0)
    for k in range(9):
        one_by_one.add(*(field[0] for field in transitions(k, 1)))
    batched.add(*transitions(0, 4))
    batched.add(*transitions(4, 5))
    a, b = one_by_one.state_dict(), batched.state_dict()
    assert a["pos"] == b["pos"]
    for name in a["storage"]:
        assert torch.equal(a["storage"][name], b["storage"][name])


@pytest.mark.parametrize(("capacity", "added"), [(100, 10), (100, 100), (50, 173)])
def test_sampling_is_uniform_over_the_filled_rows(capacity: int, added: int) -> None:
    buffer = ReplayBuffer(capacity, OBS, ACT, batch_size=1000, seed=3)
    buffer.add(*transitions(0, added))
    counts: dict[int, int] = {}
    draws = 400
    for _ in range(draws):
        batch = buffer.sample()
        values, n = torch.unique(batch.obs[:, 0], return_counts=True)
        for v, c in zip(values.tolist(), n.tolist(), strict=True):
            counts[int(v)] = counts.get(int(v), 0) + c
    filled = min(added, capacity)
    assert sorted(counts) == list(range(added - filled, added))  # every stored row, no other
    expected = draws * 1000 / filled
    observed = np.array(list(counts.values()))
    chi2 = float(((observed - expected) ** 2 / expected).sum())
    # χ² with filled − 1 degrees of freedom: mean filled − 1, std √(2(filled − 1)).
    assert chi2 < (filled - 1) + 5 * np.sqrt(2 * (filled - 1))
    # A sampled row carries its own fields together.
    batch = buffer.sample()
    assert torch.equal(batch.next_obs, batch.obs + 0.5)
    assert torch.equal(batch.rewards, batch.obs[:, 0] * 10.0)


def test_same_seed_same_batches_other_seed_other_batches() -> None:
    def draws(seed: int) -> list[torch.Tensor]:
        buffer = ReplayBuffer(64, OBS, ACT, batch_size=16, seed=seed)
        buffer.add(*transitions(0, 64))
        return [buffer.sample().obs.clone() for _ in range(5)]

    assert all(torch.equal(a, b) for a, b in zip(draws(1), draws(1), strict=True))
    assert not all(torch.equal(a, b) for a, b in zip(draws(1), draws(2), strict=True))


@pytest.mark.parametrize("added", [7, 30])  # partly filled, and wrapped
def test_state_round_trip_resumes_the_same_batches_and_ring(added: int) -> None:
    buffer = ReplayBuffer(20, OBS, ACT, batch_size=8, seed=5)
    buffer.add(*transitions(0, added))
    buffer.sample()
    file = io.BytesIO()
    torch.save(buffer.state_dict(), file)
    file.seek(0)
    restored = ReplayBuffer(20, OBS, ACT, batch_size=8, seed=999)
    restored.load_state_dict(torch.load(file, weights_only=True))
    for source in (buffer, restored):  # the same further additions on both
        source.add(*transitions(added, 6))
    assert len(restored) == len(buffer)
    assert stored_indices(restored) == stored_indices(buffer)
    for _ in range(5):
        a, b = buffer.sample(), restored.sample()
        for x, y in zip(a, b, strict=True):
            assert torch.equal(x, y)


def test_sampling_into_given_rows_draws_the_same_batch_as_views_of_them() -> None:
    own = ReplayBuffer(30, OBS, ACT, batch_size=8, seed=4)
    given = ReplayBuffer(30, OBS, ACT, batch_size=8, seed=4)
    for buffer in (own, given):
        buffer.add(*transitions(0, 30))
    rows = torch.full((3, 8, given.width), -1.0)
    batch = given.sample(out=rows[1])
    expected = own.sample()
    for x, y in zip(batch, expected, strict=True):
        assert torch.equal(x, y)
    assert torch.equal(rows[[0, 2]], torch.full((2, 8, given.width), -1.0))  # rest untouched
    stacked = given.split(rows)  # fields of (K, B, width) rows keep the leading dims
    assert stacked.obs.shape == (3, 8, OBS) and stacked.dones.shape == (3, 8)
    assert torch.equal(stacked.next_obs[1], batch.next_obs)
    assert stacked.obs.data_ptr() == rows.data_ptr()  # views, no copies


def test_loading_into_another_shape_is_refused() -> None:
    state = ReplayBuffer(20, OBS, ACT, batch_size=8, seed=0).state_dict()
    with pytest.raises(ValueError, match="capacity"):
        ReplayBuffer(10, OBS, ACT, batch_size=8, seed=0).load_state_dict(state)
    buffer = ReplayBuffer(20, OBS, ACT, batch_size=8, seed=0)
    buffer.add(*transitions(0, 3))
    with pytest.raises(ValueError, match="obs"):
        ReplayBuffer(20, OBS + 1, ACT, batch_size=8, seed=0).load_state_dict(buffer.state_dict())


def test_malformed_additions_and_empty_sampling_are_refused() -> None:
    buffer = ReplayBuffer(10, OBS, ACT, batch_size=4, seed=0)
    with pytest.raises(RuntimeError, match="empty"):
        buffer.sample()
    obs, act, rew, nxt, done = transitions(0, 3)
    with pytest.raises(ValueError, match="shape"):
        buffer.add(obs[:, :3], act, rew, nxt, done)
    with pytest.raises(ValueError, match="batch sizes"):
        buffer.add(obs, act[:2], rew, nxt, done)
    assert len(buffer) == 0
