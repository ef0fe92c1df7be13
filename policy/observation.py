"""The policy observation: the one function every fidelity level and the offboard
controller use to turn what the vehicle knows into what the policy sees.

The ``navstack`` protocol's layouts (normalised; every component then lies in [−1, 1]
and is clipped there):

- aerial (26): 20 LIDAR ranges / ``max_range_m``, the 3 previous actions mapped linearly
  from [low, high] to [−1, 1], 3D distance to the goal / the training arena's diagonal
  (:func:`distance_normaliser_m`), heading angle to the goal in x-y / π, elevation angle to
  the goal / π;
- terrestrial (14): 10 LIDAR ranges / ``max_range_m``, planar distance / the diagonal,
  heading angle / π, current linear speed / 0.25 m/s, current yaw rate / 0.25 rad/s.

The ``authors`` protocol's layouts (raw, in metres and radians, as their code builds
them; angles counter-clockwise, as ROS counts them):

- terrestrial (14; raulsteinmetz/ros2-rl@5339794 ``get_state``): 10 LIDAR ranges (no
  return: the maximum range), planar distance to the goal, heading angle to the goal,
  then the *commanded* linear speed |a₀| and yaw rate 2·a₁ of the action just applied;
- aerial (26; ricardoGrando/hydrone_deep_rl_jint@d224208 ``getState``): 20 LIDAR ranges
  (no return: :data:`AUTHORS_NO_RETURN_M`), the 3 previous actions as sent, heading angle,
  elevation angle, 3D distance.

Angles: heading is the goal's bearing minus the body's yaw, wrapped to (−π, π];
elevation is atan2 of the goal's height above the vehicle over the planar distance.
Frames: positions in local NED [m], yaw from north, clockwise seen from above [rad]; the
authors' layouts negate heading and yaw rates into their counter-clockwise sense.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from policy.tasks import TaskSpec
from sitl.world import World, load_world

Array = NDArray[np.float64]

AUTHORS_NO_RETURN_M = 20.0
"""What the group's aerial code reads for a beam without a return [m] (``inf`` -> 20.0)."""


def arena_diagonal_m(spec: TaskSpec, world: World) -> float:
    """An arena's diagonal [m], through its height for aerial."""
    side = 2.0 * world.half_size
    if not spec.aerial:
        return math.hypot(side, side)
    return math.hypot(side, side, world.height)


@functools.cache
def distance_normaliser_m(spec: TaskSpec) -> float:
    """The distance normaliser of a task [m]: the diagonal of its training world
    (:func:`arena_diagonal_m`), used in every world, so that a policy's inputs mean the
    same in an arena of another size."""
    return arena_diagonal_m(spec, load_world(spec.default_world))


def observation_names(spec: TaskSpec) -> list[str]:
    """The observation's components in order (the module docstring's layouts)."""
    names = [f"lidar_{k}" for k in range(spec.lidar.beams)]
    if spec.protocol == "authors":
        if spec.aerial:
            names += [f"previous_{a}" for a in spec.action_names]
            return [*names, "heading_ccw", "elevation", "distance"]
        return [*names, "distance", "heading_ccw", "commanded_speed", "commanded_yaw_rate_ccw"]
    if spec.aerial:
        names += [f"previous_{a}" for a in spec.action_names]
        return [*names, "distance", "heading", "elevation"]
    return [*names, "distance", "heading", "speed", "yaw_rate"]


def task_interface(spec: TaskSpec) -> dict[str, Any]:
    """The task's interface as a policy file (:mod:`policy.policy_file`) and an exported
    actor (:mod:`policy.onnx_export`) record it: what the actor's inputs and outputs mean."""
    return {
        "robot": spec.robot,
        "protocol": spec.protocol,
        "observation_size": spec.observation_size,
        "observation_names": observation_names(spec),
        "lidar_beams": spec.lidar.beams,
        "lidar_max_range_m": spec.lidar.max_range_m,
        "distance_normaliser_m": distance_normaliser_m(spec),
        "action_names": list(spec.action_names),
        "action_low": list(spec.action_low),
        "action_high": list(spec.action_high),
        "control_period_s": spec.control_period_s,
    }


def interface_differences(interface: dict[str, Any], spec: TaskSpec) -> str:
    """How a recorded task interface differs from the task's as this code builds it
    (``key: file …, here …`` for each key that differs), ``""`` when it does not."""
    expected = task_interface(spec)
    differing = sorted(k for k in expected if interface.get(k) != expected[k])
    return "; ".join(f"{k}: file {interface.get(k)!r}, here {expected[k]!r}" for k in differing)


def observation_bounds(spec: TaskSpec) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """(low, high) of each observation component: [−1, 1] for the normalised layouts;
    the raw layouts' own ranges, distances up to the training arena's diagonal
    (:func:`distance_normaliser_m`; a larger world can exceed it)."""
    n = spec.observation_size
    if spec.protocol != "authors":
        return np.full(n, -1.0, np.float32), np.full(n, 1.0, np.float32)
    beams, action_low, action_high = spec.lidar.beams, *spec.action_bounds()
    pi, diagonal = math.pi, distance_normaliser_m(spec)
    if spec.aerial:
        low = [0.0] * beams + list(action_low) + [-pi, -pi / 2, 0.0]
        high = [AUTHORS_NO_RETURN_M] * beams + list(action_high) + [pi, pi / 2, diagonal]
    else:
        # Commanded speed |a0| and yaw rate 2·a1.
        speed, yaw_rate = action_high[0], 2.0 * action_high[1]
        low = [0.0] * beams + [0.0, -pi, 0.0, -yaw_rate]
        high = [spec.lidar.max_range_m] * beams + [diagonal, pi, speed, yaw_rate]
    return np.array(low, np.float32), np.array(high, np.float32)


def wrap_angle(angle: Array) -> Array:
    """Angles wrapped to (−π, π] [rad]."""
    wrapped: Array = np.pi - np.mod(np.pi - np.asarray(angle, dtype=np.float64), 2 * np.pi)
    return wrapped


def build_observation(
    spec: TaskSpec,
    ranges_m: Array,
    position_ned_m: Array,
    yaw_rad: Array,
    goal_ned_m: Array,
    previous_action: Array,
    speed_mps: Array,
    yaw_rate_radps: Array,
    diagonal_m: float,
) -> tuple[NDArray[np.float32], dict[str, Array]]:
    """Normalised observations (N, ``spec.observation_size``) float32, and the raw values.

    Args:
        spec: the task (fixes the layout).
        ranges_m: (N, beams) LIDAR ranges [m].
        position_ned_m: (N, 3) vehicle position [m].
        yaw_rad: (N,) heading [rad].
        goal_ned_m: (N, 3) goal position [m].
        previous_action: (N, action_dim) last action in physical units (aerial, and the
            authors' terrestrial layout).
        speed_mps: (N,) current forward speed [m/s] (navstack terrestrial only).
        yaw_rate_radps: (N,) current yaw rate [rad/s] (navstack terrestrial only).
        diagonal_m: distance normaliser, see :func:`arena_diagonal_m` [m] (navstack only).

    Returns:
        The observations and a dict of raw (unnormalised) components: ``ranges_m``,
        ``distance_m``, ``heading_rad``, and ``elevation_rad`` (aerial) or ``speed_mps``
        and ``yaw_rate_radps`` (terrestrial).

    Raises:
        ValueError: on wrongly shaped or non-finite input.
    """
    ranges = _rows(ranges_m, spec.lidar.beams, "ranges_m")
    n = len(ranges)
    position = _rows(position_ned_m, 3, "position_ned_m", n)
    goal = _rows(goal_ned_m, 3, "goal_ned_m", n)
    yaw = _vector(yaw_rad, n, "yaw_rad")
    delta = goal - position
    planar = np.hypot(delta[:, 0], delta[:, 1])
    heading = wrap_angle(np.arctan2(delta[:, 1], delta[:, 0]) - yaw)
    raw: dict[str, Array] = {"ranges_m": ranges, "heading_rad": heading}
    if spec.protocol == "authors":
        action = _rows(previous_action, spec.action_dim, "previous_action", n)
        return _authors_observation(spec, raw, delta, planar, action)
    parts = [ranges / spec.lidar.max_range_m]
    if spec.aerial:
        action = _rows(previous_action, spec.action_dim, "previous_action", n)
        low, high = spec.action_bounds()
        distance = np.linalg.norm(delta, axis=1)
        elevation = np.arctan2(-delta[:, 2], planar)
        raw |= {"distance_m": distance, "elevation_rad": elevation}
        parts += [
            2.0 * (action - low) / (high - low) - 1.0,
            np.stack([distance / diagonal_m, heading / np.pi, elevation / np.pi], axis=1),
        ]
    else:
        speed = _vector(speed_mps, n, "speed_mps")
        yaw_rate = _vector(yaw_rate_radps, n, "yaw_rate_radps")
        raw |= {"distance_m": planar, "speed_mps": speed, "yaw_rate_radps": yaw_rate}
        v_max, w_max = spec.action_high[0], spec.action_high[1]
        parts.append(
            np.stack([planar / diagonal_m, heading / np.pi, speed / v_max, yaw_rate / w_max], 1)
        )
    obs = np.clip(np.concatenate(parts, axis=1), -1.0, 1.0).astype(np.float32)
    return obs, raw


def _authors_observation(
    spec: TaskSpec, raw: dict[str, Array], delta: Array, planar: Array, action: Array
) -> tuple[NDArray[np.float32], dict[str, Array]]:
    """The authors' raw layouts (module docstring), with ``raw`` as for navstack's."""
    ranges, heading_ccw = raw["ranges_m"], -raw["heading_rad"]
    if spec.aerial:
        distance = np.linalg.norm(delta, axis=1)
        elevation = np.arctan2(-delta[:, 2], planar)
        raw |= {"distance_m": distance, "elevation_rad": elevation}
        readings = np.where(ranges >= spec.lidar.max_range_m, AUTHORS_NO_RETURN_M, ranges)
        tail = np.stack([heading_ccw, elevation, distance], axis=1)
        obs = np.concatenate([readings, action, tail], axis=1)
    else:
        commanded = np.stack([np.abs(action[:, 0]), 2.0 * action[:, 1]], axis=1)
        raw |= {"distance_m": planar}
        obs = np.concatenate([ranges, planar[:, None], heading_ccw[:, None], commanded], axis=1)
    return obs.astype(np.float32), raw


def _rows(values: Array, width: int, name: str, n: int | None = None) -> Array:
    a = np.asarray(values, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != width or (n is not None and len(a) != n):
        expected = f"({n if n is not None else 'N'}, {width})"
        raise ValueError(f"{name}: expected shape {expected}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: non-finite values")
    return a


def _vector(values: Array, n: int, name: str) -> Array:
    a = np.asarray(values, dtype=np.float64)
    if a.shape != (n,):
        raise ValueError(f"{name}: expected shape ({n},), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: non-finite values")
    return a
