"""A policy file carries the SHA-256 of its contents: any change to them is refused, and a
reader fuzzed with mutated files either loads a policy or says why it cannot."""

from __future__ import annotations

import contextlib
import tempfile
import warnings
import zipfile
from pathlib import Path
from typing import Any

import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from mission.bundled import bundled_policies, bundled_policy
from policy.policy_file import (
    DIGEST_KEY,
    PolicyFileError,
    load_policy,
    policy_digest,
)
from tests.fuzzing import FUZZ


def tensor_data_span(path: Path) -> tuple[int, int]:
    """Where the bytes of the file's largest tensor lie in it (start, end)."""
    with zipfile.ZipFile(path) as archive:
        info = max(
            (i for i in archive.infolist() if "/data/" in i.filename), key=lambda i: i.file_size
        )
    with path.open("rb") as f:  # the local header: 30 bytes, the name, the extra field
        f.seek(info.header_offset + 26)
        name_length, extra_length = (int.from_bytes(f.read(2), "little") for _ in range(2))
    start = info.header_offset + 30 + name_length + extra_length
    return start, start + info.file_size


def flip_bits(data: bytes, span: tuple[int, int], count: int, seed: int = 0) -> bytes:
    rng = torch.Generator().manual_seed(seed)
    out = bytearray(data)
    bits = torch.randperm((span[1] - span[0]) * 8, generator=rng)[:count].tolist()
    for bit in bits:
        out[span[0] + bit // 8] ^= 1 << (bit % 8)
    return bytes(out)


@pytest.mark.parametrize("name", bundled_policies())
def test_the_bundled_policies_are_verified(name: str) -> None:
    assert load_policy(bundled_policy(name)).verified


def test_two_hundred_flipped_weight_bits_are_refused(tmp_path: Path) -> None:
    good = bundled_policy("aerial")
    bad = tmp_path / "flipped.pt"
    bad.write_bytes(flip_bits(good.read_bytes(), tensor_data_span(good), 200))
    with pytest.raises(PolicyFileError, match="do not match their SHA-256 digest"):
        load_policy(bad)


def test_a_changed_tensor_or_record_breaks_the_digest(tmp_path: Path) -> None:
    for mutate in (
        lambda d: d["actor"]["net.0.weight"].view(-1)[17].mul_(1.0001),
        lambda d: d["training"].update(eta=2),
        lambda d: d["task"].update(control_period_s=0.25),
    ):
        data = torch.load(bundled_policy("aerial"), weights_only=True)
        mutate(data)  # a file re-saved by hand, its digest left as it was
        torch.save(data, tmp_path / "changed.pt")
        with pytest.raises(PolicyFileError, match="SHA-256"):
            load_policy(tmp_path / "changed.pt")


@pytest.mark.parametrize(
    ("entry", "value"),
    [
        ("action_low", []),
        ("action_high", torch.zeros(0)),
        ("action_low", torch.zeros(3)),  # the terrestrial task has 2 actions
        ("net.2.weight", torch.zeros(0, 3)),
        ("net.4.weight", torch.zeros(2)),
    ],
)
def test_an_actor_of_impossible_shape_is_refused_before_it_is_built(
    tmp_path: Path, entry: str, value: Any
) -> None:
    """Digest intact, shapes impossible: refused as corrupt, without torch building (and
    warning about) a layer of zero width first."""
    data = torch.load(bundled_policy("terrestrial"), weights_only=True)
    data["actor"][entry] = value
    data[DIGEST_KEY] = policy_digest(data)
    torch.save(data, tmp_path / "shaped.pt")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(PolicyFileError, match="corrupt policy"):
            load_policy(tmp_path / "shaped.pt")


def test_a_file_from_before_digests_loads_unverified_and_its_zip_crcs_are_checked(
    tmp_path: Path,
) -> None:
    data = torch.load(bundled_policy("terrestrial"), weights_only=True)
    del data[DIGEST_KEY]
    old = tmp_path / "old.pt"
    torch.save(data, old)
    policy = load_policy(old)
    assert not policy.verified
    damaged = tmp_path / "damaged.pt"
    damaged.write_bytes(flip_bits(old.read_bytes(), tensor_data_span(old), 200, seed=1))
    with pytest.raises(PolicyFileError, match="fails its zip CRC check"):
        load_policy(damaged)


def test_the_digest_covers_every_value() -> None:
    data = torch.load(bundled_policy("terrestrial"), weights_only=True)
    digest = policy_digest(data)
    assert digest == data[DIGEST_KEY] == policy_digest({**data, DIGEST_KEY: "anything"})
    assert policy_digest({**data, "version": 1.0}) != digest  # 1.0 is not 1
    assert policy_digest({**data, "extra": None}) != digest


# ---------------------------------------------------------------------------- fuzz

_SOURCE = bundled_policy("terrestrial").read_bytes()


@FUZZ
@given(
    st.lists(st.tuples(st.integers(0, len(_SOURCE) - 1), st.integers(1, 255)), max_size=8),
    st.one_of(st.none(), st.integers(0, len(_SOURCE))),
)
def test_fuzz_mutated_bytes_load_or_are_refused(
    flips: list[tuple[int, int]], cut: int | None
) -> None:
    data = bytearray(_SOURCE)
    for position, mask in flips:
        data[position] ^= mask
    with tempfile.TemporaryDirectory() as work:
        path = Path(work) / "mutated.pt"
        path.write_bytes(bytes(data[:cut]))
        try:
            policy = load_policy(path)
        except PolicyFileError as exc:
            assert str(exc).startswith(f"{path}: ")
        else:  # only bytes no check reads (zip padding, say) were changed
            assert policy.verified


values = st.recursive(
    st.none() | st.booleans() | st.integers(-3, 300) | st.floats() | st.text(max_size=5),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=4), inner,
                                                                max_size=3),
    max_leaves=6,
)  # fmt: skip


@FUZZ
@given(
    st.sampled_from(["format", "version", "actor", "task", "training", DIGEST_KEY]),
    st.text(max_size=20),
    values,
    st.booleans(),
)
def test_fuzz_mutated_entries_load_or_are_refused(
    section: str, key: str, value: Any, re_digest: bool
) -> None:
    """An entry (or a field of a section) replaced by any value, the digest recomputed or
    not: a policy, or PolicyFileError."""
    data = torch.load(bundled_policy("terrestrial"), weights_only=True)
    inner = data[section]
    if isinstance(inner, dict) and key:
        target = key if key in inner or not inner else sorted(inner)[len(key) % len(inner)]
        inner[target] = value
    else:
        data[section] = value
    if re_digest:
        data[DIGEST_KEY] = policy_digest(data)
    with tempfile.TemporaryDirectory() as work:
        path = Path(work) / "mutated.pt"
        torch.save(data, path)
        with contextlib.suppress(PolicyFileError):
            load_policy(path)
