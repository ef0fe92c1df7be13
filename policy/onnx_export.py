"""``navstack export``: a policy's actor as an ONNX model a companion computer runs with
onnxruntime alone (:mod:`policy.onnx_policy`), without torch or navstack's training code.

The graph is built node by node from the actor's weights with the ``onnx`` package (no
tracing): input ``observation`` ``(batch, observation_size)`` float32, the observation of
:func:`policy.observation.build_observation`; one ``Gemm`` per layer with ``Relu`` between,
``Tanh`` at the end, times the actor's output range when it is not 1 (the authors' wide
terrestrial actor), then :meth:`policy.td3.Actor.to_env` exactly: ``centre + half_range ·
a`` clipped to ``[action_low, action_high]`` per component (``Max`` then ``Min``); output
``action`` ``(batch, action_dim)`` float32 in the task's physical units.

The model's metadata (``metadata_props``) carries what the numbers mean:

- ``navstack.format`` and ``navstack.version``: :data:`policy.onnx_policy.FORMAT` and
  :data:`~policy.onnx_policy.VERSION`;
- ``navstack.task``: the task interface of the policy file (:func:`policy.observation.
  task_interface`: robot, protocol, observation size and component names, the
  normalisation constants, action names and bounds, control period), JSON;
- ``navstack.observation_units`` and ``navstack.action_units``: each component's unit or
  scaling, JSON lists in layout order;
- ``navstack.lidar``: the beams' azimuths [deg, clockwise from forward] and span [m];
- ``navstack.training``: the policy file's training record, JSON.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict
from pathlib import Path

import numpy as np
import onnx
from numpy.typing import NDArray
from onnx import TensorProto, helper, numpy_helper
from torch import Tensor, nn

from policy.observation import distance_normaliser_m, observation_names, task_interface
from policy.onnx_policy import FORMAT, VERSION
from policy.policy_file import Policy
from policy.tasks import TaskSpec

OPSET = 17
"""The ONNX operator set (onnxruntime has run it since 1.13)."""


def observation_units(spec: TaskSpec) -> list[str]:
    """Each observation component's unit or scaling, in layout order (the layouts of
    :mod:`policy.observation`)."""
    normaliser = distance_normaliser_m(spec)
    max_range = spec.lidar.max_range_m
    units = []
    for name in observation_names(spec):
        if spec.protocol == "authors":
            raw = {"distance": "m", "heading_ccw": "rad, counter-clockwise", "elevation": "rad"}
            if name.startswith("lidar_"):
                units.append("m")
            elif name.startswith("previous_"):
                units.append("as sent: " + name.removeprefix("previous_"))
            elif name == "commanded_speed":
                units.append("m/s")
            elif name == "commanded_yaw_rate_ccw":
                units.append("rad/s, counter-clockwise")
            else:
                units.append(raw[name])
            continue
        if name.startswith("lidar_"):
            units.append(f"range [m] / {max_range:g}")
        elif name.startswith("previous_"):
            units.append("action mapped from [low, high] to [-1, 1]")
        elif name == "distance":
            units.append(f"distance [m] / {normaliser:.6g}")
        elif name in ("heading", "elevation"):
            units.append("angle [rad] / pi")
        elif name == "speed":
            units.append("speed [m/s] / 0.25")
        else:
            units.append("yaw rate [rad/s] / 0.25")
    return units


def action_units(spec: TaskSpec) -> list[str]:
    """Each action component's unit, from its name (``*_mps``, ``*_radps``, ``*_rad``)."""
    suffixes = {"_mps": "m/s", "_radps": "rad/s", "_rad": "rad"}
    units = []
    for name in spec.action_names:
        unit = next((u for s, u in suffixes.items() if name.endswith(s)), "")
        units.append(unit)
    return units


def actor_graph(policy: Policy) -> onnx.ModelProto:
    """The actor with its action scaling and clip as an ONNX model (module docstring)."""
    actor, spec = policy.actor, policy.spec
    linears = [m for m in actor.net if isinstance(m, nn.Linear)]
    initialisers = []
    nodes = []
    value = "observation"
    for index, layer in enumerate(linears):
        weight, bias = f"layer{index}.weight", f"layer{index}.bias"
        initialisers.append(numpy_helper.from_array(_f32(layer.weight), weight))
        initialisers.append(numpy_helper.from_array(_f32(layer.bias), bias))
        out = f"layer{index}"
        nodes.append(helper.make_node("Gemm", [value, weight, bias], [out], transB=1))
        value = out
        activation = "Relu" if index < len(linears) - 1 else "Tanh"
        nodes.append(helper.make_node(activation, [value], [f"{out}.{activation.lower()}"]))
        value = f"{out}.{activation.lower()}"
    if actor.output_range != 1.0:
        initialisers.append(
            numpy_helper.from_array(np.array(actor.output_range, np.float32), "output_range")
        )
        nodes.append(helper.make_node("Mul", [value, "output_range"], ["normalised"]))
        value = "normalised"
    low, high = _f32(actor.action_low), _f32(actor.action_high)
    # As Actor.to_env computes them, in float32.
    half_range = np.float32(0.5) * (high - low)
    centre = np.float32(0.5) * (high + low)
    for name, array in (("half_range", half_range), ("centre", centre),
                        ("action_low", low), ("action_high", high)):  # fmt: skip
        initialisers.append(numpy_helper.from_array(array, name))
    nodes += [
        helper.make_node("Mul", [value, "half_range"], ["scaled"]),
        helper.make_node("Add", ["centre", "scaled"], ["unclipped"]),
        helper.make_node("Max", ["unclipped", "action_low"], ["above_low"]),
        helper.make_node("Min", ["above_low", "action_high"], ["action"]),
    ]
    graph = helper.make_graph(
        nodes,
        "navstack_actor",
        [helper.make_tensor_value_info("observation", TensorProto.FLOAT,
                                       ["batch", spec.observation_size])],
        [helper.make_tensor_value_info("action", TensorProto.FLOAT, ["batch", spec.action_dim])],
        initialisers,
    )  # fmt: skip
    model = helper.make_model(
        graph, opset_imports=[helper.make_opsetid("", OPSET)], producer_name="navstack"
    )
    model.ir_version = 8  # what onnxruntime 1.13 and later read
    azimuths = [round(math.degrees(a), 6) for a in spec.lidar.azimuths_rad.tolist()]
    metadata = {
        "navstack.format": FORMAT,
        "navstack.version": str(VERSION),
        "navstack.task": json.dumps(task_interface(spec)),
        "navstack.observation_units": json.dumps(observation_units(spec)),
        "navstack.action_units": json.dumps(action_units(spec)),
        "navstack.lidar": json.dumps({
            "azimuths_deg_clockwise": azimuths,
            "min_range_m": spec.lidar.min_range_m,
            "max_range_m": spec.lidar.max_range_m,
        }),
        "navstack.training": json.dumps(asdict(policy.training)),
    }  # fmt: skip
    helper.set_model_props(model, metadata)
    onnx.checker.check_model(model, full_check=True)
    return model


def export_onnx(policy: Policy, path: Path) -> None:
    """Write the policy's actor as an ONNX model (module docstring)."""
    model = actor_graph(policy)
    path.parent.mkdir(parents=True, exist_ok=True)
    onnx.save_model(model, str(path))


def _f32(tensor: Tensor) -> NDArray[np.float32]:
    """A torch tensor's values as a float32 array."""
    return np.asarray(tensor.detach().cpu().numpy(), dtype=np.float32)
