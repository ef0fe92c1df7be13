"""Policy files: a trained actor with everything needed to fly it and to know where it
came from.

A policy file (``.pt``, written with :func:`torch.save`, read with
``torch.load(weights_only=True)``, so loading runs no code) holds:

- ``format`` ``"navstack-policy"`` and ``version`` :data:`VERSION`;
- ``actor``: the actor's weights and its action bounds (:meth:`policy.td3.Actor.from_state_dict`);
- ``task``: the robot, the protocol (:func:`policy.tasks.task`) and the task's
  interface — observation size and component names, the normalisation constants (LIDAR
  maximum range, distance normaliser, action bounds), the action names and bounds, the
  control period — as the code that trained it built them;
- ``training``: η, seed, preset, world, fidelity, episodes and environment steps, the
  training command line and the git commit of the code (``-dirty`` if it had local
  changes);
- ``sha256``: the SHA-256 of everything above (:func:`policy_digest`: every tensor's
  dtype, shape and bytes, every value of the metadata), so that any change to the file's
  contents shows.

:func:`load_policy` checks all of it against the task as this code builds it and refuses,
with the reason, a file that is not a policy file, is corrupt (its zip archive's CRCs or
its digest do not match its contents), is of another version, or whose interface differs
(another observation layout or normalisation would make the actor's inputs mean something
else). A file without a digest was written before policy files had one: it loads with
:attr:`Policy.verified` false, checked by its zip CRCs alone. :mod:`policy.onnx_export`
writes the actor as ONNX for a companion computer.
"""

from __future__ import annotations

import hashlib
import math
import os
import subprocess
import tempfile
import zipfile
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import ArrayLike, NDArray
from torch import Tensor, nn

from policy.observation import interface_differences, task_interface
from policy.tasks import PROTOCOLS, TASKS, Protocol, Robot, TaskSpec, task
from policy.td3 import Actor

FORMAT = "navstack-policy"
VERSION = 1
DIGEST_KEY = "sha256"
"""The policy file's entry holding :func:`policy_digest` of the others."""


class PolicyFileError(ValueError):
    """A file that cannot be used as a policy; the message says which file and why."""


@dataclass(frozen=True)
class TrainingRecord:
    """Where a policy came from.

    Attributes:
        eta: the policy delay η.
        seed: the training seed.
        preset: the hyperparameter preset (:mod:`policy.presets`).
        world: the training world's name.
        fidelity: the training fidelity level.
        episodes: training episodes completed.
        env_steps: environment steps taken.
        command: the command line that trained it.
        commit: git commit of the code (``"unknown"`` outside a checkout).
        selection: ``"best"`` (best 100-episode moving-average reward) or ``"final"``.
        moving_average_reward: the 100-episode moving-average reward when it was saved.
    """

    eta: int
    seed: int
    preset: str
    world: str
    fidelity: str
    episodes: int
    env_steps: int
    command: str
    commit: str
    selection: str
    moving_average_reward: float = math.nan


@dataclass
class Policy:
    """A loaded policy: the actor, the task it flies and its training record."""

    actor: Actor
    spec: TaskSpec
    training: TrainingRecord
    path: Path | None = None
    verified: bool = True
    """Whether the file's digest was checked (false: a file from before digests)."""
    _device: torch.device = field(default_factory=lambda: torch.device("cpu"))

    @property
    def robot(self) -> Robot:
        return self.spec.robot

    def act(self, obs: ArrayLike) -> NDArray[np.float32]:
        """Actions in physical units for one observation ``(obs_dim,)`` or a batch
        ``(n, obs_dim)``; no exploration."""
        obs_array = np.asarray(obs, dtype=np.float32)
        with torch.no_grad():
            batch = torch.from_numpy(obs_array.reshape(-1, self.spec.observation_size))
            action = self.actor.to_env(self.actor(batch)).numpy()
        return action.reshape(*obs_array.shape[:-1], self.spec.action_dim)


def git_commit(directory: Path | None = None) -> str:
    """The checkout's commit, with ``-dirty`` when tracked files have local changes."""
    cwd = directory or Path(__file__).resolve().parent
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=cwd,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return f"{commit}-dirty" if dirty else commit


def atomic_save(obj: Any, path: Path) -> None:
    """``torch.save`` to a temporary file beside ``path``, then rename: a reader (or a
    crash) never sees half a file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save(obj, f)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _feed(value: Any, h: Any) -> None:
    """Feed ``value`` (nested dicts, lists, tensors, numbers, strings) into the hash ``h``,
    each item tagged with its kind so that no two values feed the same bytes."""
    if isinstance(value, dict):
        h.update(b"{%d" % len(value))
        for key, item in sorted(value.items(), key=lambda kv: (type(kv[0]).__name__, repr(kv[0]))):
            _feed(key, h)
            _feed(item, h)
    elif isinstance(value, list | tuple):
        h.update(b"[%d" % len(value))
        for item in value:
            _feed(item, h)
    elif isinstance(value, Tensor):
        data = value.detach().cpu().contiguous().reshape(-1).view(torch.uint8).numpy()
        h.update(f"T{value.dtype}{tuple(value.shape)}:{data.size}:".encode())
        h.update(data.tobytes())
    elif isinstance(value, str):
        encoded = value.encode()
        h.update(b"s%d:" % len(encoded) + encoded)
    else:  # bool, int, float, None; repr is exact for floats (NaN included)
        h.update(f"{type(value).__name__}:{value!r};".encode())


def policy_digest(data: dict[str, Any]) -> str:
    """The SHA-256 (hex) of a policy file's entries but the digest itself."""
    h = hashlib.sha256()
    _feed({k: v for k, v in data.items() if k != DIGEST_KEY}, h)
    return h.hexdigest()


def save_policy(
    path: Path, actor_state: dict[str, Tensor], spec: TaskSpec, training: TrainingRecord
) -> None:
    """Write a policy file (atomically), with its digest."""
    data: dict[str, Any] = {
        "format": FORMAT,
        "version": VERSION,
        "actor": actor_state,
        "task": task_interface(spec),
        "training": asdict(training),
    }
    data[DIGEST_KEY] = policy_digest(data)
    atomic_save(data, path)


def _zip_damage(path: Path) -> str | None:
    """What in the file's zip archive fails its CRC-32 check, or None (also for a file
    that is no zip archive: torch's loader has judged those)."""
    try:
        archive = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError):
        return None
    with archive:
        try:
            member = archive.testzip()
        except (zipfile.BadZipFile, OSError, EOFError, ValueError, NotImplementedError) as exc:
            return f"its zip archive is damaged ({exc})"
    return None if member is None else f"{member} fails its zip CRC check"


def load_policy(
    path: Path | str, robot: Robot | None = None, protocol: Protocol | None = None
) -> Policy:
    """Read and check a policy file (see the module docstring).

    Args:
        path: the file.
        robot: if given, the robot the caller is about to fly; another one is refused.
        protocol: if given, the protocol the caller is about to fly; a policy trained for
            another one is refused (a file from before protocols is ``navstack``'s).

    Raises:
        PolicyFileError: with the file and the reason.
    """
    path = Path(path)

    def fail(reason: str) -> PolicyFileError:
        return PolicyFileError(f"{path}: {reason}")

    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise fail("no such file") from None
    except Exception as exc:  # torch raises many types for a file that is not its own
        raise fail(
            f"not a readable policy file ({type(exc).__name__}: not a torch file, or it "
            "holds more than weights and plain data)"
        ) from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise fail(f"not a navstack policy file (no format {FORMAT!r})")
    saved_digest = data.get(DIGEST_KEY)
    try:
        digest = policy_digest(data)
    except (RuntimeError, TypeError, ValueError) as exc:  # a tensor no policy file holds
        raise fail(f"corrupt policy ({type(exc).__name__}: {exc})") from None
    if saved_digest is not None and saved_digest != digest:
        raise fail("corrupt policy: its contents do not match their SHA-256 digest")
    damaged = _zip_damage(path)
    if damaged is not None:
        raise fail(f"corrupt policy: {damaged}")
    if data.get("version") != VERSION:
        raise fail(f"policy file version {data.get('version')!r}; this navstack reads {VERSION}")
    for key in ("actor", "task", "training"):
        if not isinstance(data.get(key), dict):
            raise fail(f"missing or malformed {key!r} section")
    interface = data["task"]
    saved_robot = interface.get("robot")
    if not isinstance(saved_robot, str) or saved_robot not in TASKS:
        raise fail(f"unknown robot {saved_robot!r}")
    saved_protocol = interface.setdefault("protocol", "navstack")
    if not isinstance(saved_protocol, str) or saved_protocol not in PROTOCOLS:
        raise fail(f"unknown protocol {saved_protocol!r}")
    spec = task(saved_robot, saved_protocol)
    if robot is not None and robot != saved_robot:
        raise fail(f"a {saved_robot} policy cannot fly the {robot} task")
    if protocol is not None and protocol != saved_protocol:
        raise fail(
            f"trained for the {saved_protocol!r} protocol, not {protocol!r}: its observations "
            "and actions mean something else there"
        )
    try:
        differences = interface_differences(interface, spec)
    except (RuntimeError, TypeError, ValueError):  # a tensor where a number belongs
        raise fail("corrupt policy (its task section holds tensors)") from None
    if differences:
        raise fail(f"trained for another task interface ({differences})")
    try:
        actor = Actor.from_state_dict(data["actor"])
        training = TrainingRecord(**data["training"])
    except (KeyError, TypeError, RuntimeError, IndexError, AttributeError, ValueError) as exc:
        raise fail(f"corrupt policy ({type(exc).__name__}: {exc})") from None
    wrong = _mistyped_record_fields(training)
    if wrong:
        raise fail(f"corrupt policy (training record fields of the wrong type: {wrong})")
    first = next(m for m in actor.net if isinstance(m, nn.Linear))
    if first.in_features != spec.observation_size or actor.action_low.shape[0] != spec.action_dim:
        raise fail(
            f"actor maps {first.in_features} inputs to {actor.action_low.shape[0]} actions; "
            f"the {saved_robot} task has {spec.observation_size} and {spec.action_dim}"
        )
    bounds = (actor.action_low.tolist(), actor.action_high.tolist())
    if not np.allclose(bounds, spec.action_bounds()):
        raise fail(f"actor's action bounds {bounds} differ from the task's")
    if not all(torch.isfinite(t).all() for t in actor.state_dict().values()):
        raise fail("corrupt policy (non-finite weights)")
    actor.eval()
    verified = saved_digest is not None
    return Policy(actor=actor, spec=spec, training=training, path=path, verified=verified)


def _mistyped_record_fields(record: TrainingRecord) -> list[str]:
    """The fields of ``record`` whose values are not of their declared type."""
    kinds = {"int": (int,), "str": (str,), "float": (float, int)}
    return [
        f.name
        for f in fields(record)
        if isinstance(getattr(record, f.name), bool)
        or not isinstance(getattr(record, f.name), kinds[str(f.type)])
    ]
