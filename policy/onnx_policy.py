"""An exported actor (:mod:`policy.onnx_export`) run by onnxruntime, for ``navstack fly
--policy x.onnx`` on a companion computer: this module imports neither torch nor the
training code.

:func:`load_onnx_policy` reads the model's metadata, checks its format, version and task
interface against the task as this code builds it (as :func:`policy.policy_file.load_policy`
does for a policy file) and the graph's input and output shapes, and refuses, with the
reason, anything else; :class:`OnnxPolicy` then acts as a loaded policy file does.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import onnxruntime
from numpy.typing import ArrayLike, NDArray

from policy.observation import interface_differences
from policy.tasks import PROTOCOLS, TASKS, TaskSpec, task

FORMAT = "navstack-onnx-policy"
VERSION = 1


class OnnxPolicyError(ValueError):
    """A file that cannot be flown as an exported actor; the message says which and why."""


@dataclass
class OnnxPolicy:
    """An exported actor in an onnxruntime session, with the task it flies.

    Attributes:
        session: the inference session (one CPU thread: a companion computer's control
            loop, not a batch job).
        spec: the task.
        training: the policy file's training record, as exported.
        path: the model file.
    """

    session: onnxruntime.InferenceSession
    spec: TaskSpec
    training: dict[str, Any]
    path: Path

    def act(self, obs: ArrayLike) -> NDArray[np.float32]:
        """Actions in physical units for one observation ``(obs_dim,)`` or a batch
        ``(n, obs_dim)``."""
        obs_array = np.asarray(obs, dtype=np.float32)
        batch = obs_array.reshape(-1, self.spec.observation_size)
        (action,) = self.session.run(["action"], {"observation": batch})
        result: NDArray[np.float32] = np.asarray(action, dtype=np.float32)
        return result.reshape(*obs_array.shape[:-1], self.spec.action_dim)


def load_onnx_policy(path: Path | str) -> OnnxPolicy:
    """Read and check an exported actor (module docstring); :class:`OnnxPolicyError`
    with the file and the reason."""
    path = Path(path)

    def fail(reason: str) -> OnnxPolicyError:
        return OnnxPolicyError(f"{path}: {reason}")

    if not path.is_file():
        raise fail("no such file")
    options = onnxruntime.SessionOptions()
    options.intra_op_num_threads = 1
    options.inter_op_num_threads = 1
    try:
        session = onnxruntime.InferenceSession(
            str(path), options, providers=["CPUExecutionProvider"]
        )
    except Exception as exc:  # onnxruntime raises its own types for a file not its own
        raise fail(f"not a readable ONNX model ({type(exc).__name__})") from None
    meta = session.get_modelmeta().custom_metadata_map
    if meta.get("navstack.format") != FORMAT:
        raise fail(f"not a navstack actor (no format {FORMAT!r} in its metadata)")
    if meta.get("navstack.version") != str(VERSION):
        raise fail(f"actor version {meta.get('navstack.version')!r}; this navstack reads {VERSION}")
    try:
        interface = json.loads(meta["navstack.task"])
        training = json.loads(meta.get("navstack.training", "{}"))
    except (KeyError, json.JSONDecodeError) as exc:
        raise fail(f"malformed metadata ({type(exc).__name__})") from None
    robot, protocol = interface.get("robot"), interface.get("protocol")
    if robot not in TASKS or protocol not in PROTOCOLS:
        raise fail(f"unknown robot {robot!r} or protocol {protocol!r}")
    spec = task(robot, protocol)
    differences = interface_differences(interface, spec)
    if differences:
        raise fail(f"exported for another task interface ({differences})")
    inputs, outputs = session.get_inputs(), session.get_outputs()
    shapes = (
        [(i.name, i.shape[-1]) for i in inputs],
        [(o.name, o.shape[-1]) for o in outputs],
    )
    if shapes != ([("observation", spec.observation_size)], [("action", spec.action_dim)]):
        raise fail(
            f"graph maps {shapes[0]} to {shapes[1]}; the {robot} task has observation "
            f"{spec.observation_size} and action {spec.action_dim}"
        )
    return OnnxPolicy(session, spec, training, path)
