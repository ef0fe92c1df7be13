"""``navstack export`` writes the actor as ONNX; onnxruntime alone flies it, its actions
those of the policy file."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import onnx
import pytest
import torch

from mission.bundled import bundled_policy
from navstack.cli import main
from policy.onnx_export import export_onnx
from policy.onnx_policy import OnnxPolicyError, load_onnx_policy
from policy.policy_file import Policy, load_policy
from policy.train import make_env
from tests.untrained import untrained_authors_policy


def _recorded_observations(policy: Policy, steps: int = 300) -> np.ndarray:
    """The observations the policy meets flying its fast env, episode after episode."""
    env = make_env(policy.spec)
    obs, _ = env.reset(seed=3)
    seen = []
    for _ in range(steps):
        seen.append(obs)
        obs, _, terminated, truncated, _ = env.step(policy.act(obs))
        if terminated or truncated:
            obs, _ = env.reset()
    return np.asarray(seen, dtype=np.float32)


@pytest.mark.parametrize("which", ["aerial", "terrestrial", "authors-terrestrial"])
def test_the_exported_actor_acts_as_the_policy_file(tmp_path: Path, which: str) -> None:
    source = (
        untrained_authors_policy(tmp_path) if which.startswith("authors") else bundled_policy(which)
    )
    policy = load_policy(source)
    out = tmp_path / "actor.onnx"
    assert main(["export", "--policy", str(source), "--out", str(out)]) == 0
    exported = load_onnx_policy(out)
    assert exported.spec is policy.spec
    observations = _recorded_observations(policy)
    reference = policy.act(observations)
    np.testing.assert_allclose(exported.act(observations), reference, atol=1e-5, rtol=0)
    for obs, action in zip(observations[:20], reference[:20], strict=True):
        np.testing.assert_allclose(exported.act(obs), action, atol=1e-5, rtol=0)
    if which.startswith("authors"):
        with torch.no_grad():
            raw = policy.actor.to_env(policy.actor(torch.from_numpy(observations)), clip=False)
        low, high = policy.spec.action_bounds()
        assert np.any((raw.numpy() < low) | (raw.numpy() > high)), "no action was clipped"


def test_the_metadata_says_what_the_numbers_mean(tmp_path: Path) -> None:
    policy = load_policy(bundled_policy("aerial"))
    out = tmp_path / "aerial.onnx"
    export_onnx(policy, out)
    meta = {p.key: p.value for p in onnx.load(str(out)).metadata_props}
    task = json.loads(meta["navstack.task"])
    assert task["robot"] == "aerial" and task["protocol"] == "navstack"
    assert task["observation_size"] == 26 and len(task["observation_names"]) == 26
    units = json.loads(meta["navstack.observation_units"])
    assert units[0] == "range [m] / 10" and units[-1] == "angle [rad] / pi"
    assert json.loads(meta["navstack.action_units"]) == ["m/s", "m/s", "rad"]
    lidar = json.loads(meta["navstack.lidar"])
    assert lidar["azimuths_deg_clockwise"][0] == pytest.approx(-128.25)
    assert json.loads(meta["navstack.training"])["eta"] == policy.training.eta


def test_a_file_that_is_not_an_exported_actor_is_refused(tmp_path: Path) -> None:
    with pytest.raises(OnnxPolicyError, match="no such file"):
        load_onnx_policy(tmp_path / "missing.onnx")
    garbage = tmp_path / "garbage.onnx"
    garbage.write_bytes(b"not a model")
    with pytest.raises(OnnxPolicyError, match="not a readable ONNX model"):
        load_onnx_policy(garbage)
    out = tmp_path / "actor.onnx"
    export_onnx(load_policy(bundled_policy("terrestrial")), out)
    model = onnx.load(str(out))
    for prop in model.metadata_props:
        if prop.key == "navstack.task":
            task = json.loads(prop.value)
            task["lidar_max_range_m"] = 4.0
            prop.value = json.dumps(task)
    onnx.save_model(model, str(tmp_path / "other.onnx"))
    with pytest.raises(OnnxPolicyError, match=r"another task interface.*lidar_max_range_m"):
        load_onnx_policy(tmp_path / "other.onnx")
    del model.metadata_props[:]
    onnx.save_model(model, str(tmp_path / "bare.onnx"))
    with pytest.raises(OnnxPolicyError, match="not a navstack actor"):
        load_onnx_policy(tmp_path / "bare.onnx")
