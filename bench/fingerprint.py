"""Behaviour fingerprints: hashes of what navstack computes, to show a change of shape left
its behaviour alone.

Each entry runs one deterministic piece of navstack and hashes its results:

- ``train-*``: ``navstack train`` runs (fast and full fidelity, both robots, with learning
  steps): the actors' and the checkpoint's tensors and numbers, and ``episodes.csv``
  without its wall-clock column (the command line and the git commit, which a policy
  file records, are left out);
- ``reproduce-tiny``: ``navstack reproduce --budget tiny --protocol navstack`` (batched
  learning, evaluation, statistics): every table and ``study.json`` without its timings;
- ``eval-*``: ``navstack eval`` JSONs and trajectories of the bundled policies, fast and
  full fidelity;
- ``sitl-*``: a scripted MAVLink session with the SITL server in process, the peer's
  messages handed to the server at fixed sim times: every frame the vehicle sends, with
  the sim time it left at (a copter takeoff, offboard flight and landing; a rover mission).

``python bench/fingerprint.py --out a.json`` writes them; ``--compare a.json b.json``
says which differ. The hashes hold for one machine kind and one set of library versions
(the float results of torch's kernels depend on both).
"""

from __future__ import annotations

import argparse
import csv
import functools
import hashlib
import io
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parent.parent
NAVSTACK = [sys.executable, "-m", "navstack"]
SYSID = 61
"""The scripted sessions' vehicle."""
UNRECORDED = {"command", "commit", "written", "policy", "out_dir"}
"""Keys whose values say where and when a run was made, not what it computed (so do the
timings: keys ending in ``wall_s`` or ``per_s``)."""


def _digest(value: Any, h: Any) -> None:
    """Feed a nested structure of tensors, arrays, numbers and strings into ``h``."""
    import numpy as np
    import torch

    if isinstance(value, dict):
        for key in sorted(value, key=str):
            if key in UNRECORDED or str(key).endswith(("wall_s", "per_s")):
                continue
            h.update(f"<{key}>".encode())
            _digest(value[key], h)
    elif isinstance(value, list | tuple):
        h.update(b"[")
        for item in value:
            _digest(item, h)
        h.update(b"]")
    elif isinstance(value, torch.Tensor):
        h.update(str(value.dtype).encode() + str(tuple(value.shape)).encode())
        h.update(value.detach().cpu().contiguous().reshape(-1).view(torch.uint8).numpy().tobytes())
    elif isinstance(value, np.ndarray):
        h.update(str(value.dtype).encode() + str(value.shape).encode())
        h.update(np.ascontiguousarray(value).tobytes())
    elif isinstance(value, float):
        h.update(b"nan" if math.isnan(value) else float.hex(value).encode())
    else:
        h.update(repr(value).encode())


def _hash(value: Any) -> str:
    h = hashlib.sha256()
    _digest(value, h)
    return h.hexdigest()


def _run(args: list[str], cwd: Path) -> None:
    # The code of this checkout, whatever the environment has installed.
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    done = subprocess.run(
        [*NAVSTACK, *args], cwd=cwd, env=env, capture_output=True, text=True, check=False
    )
    if done.returncode != 0:
        raise RuntimeError(f"navstack {' '.join(args)} failed:\n{done.stderr[-3000:]}")


def _csv_without(path: Path, drop: set[str]) -> list[list[str]]:
    rows = list(csv.reader(io.StringIO(path.read_text())))
    keep = [i for i, name in enumerate(rows[0]) if name not in drop]
    return [[row[i] for i in keep] for row in rows]


def _run_dir(run: Path) -> dict[str, Any]:
    import torch

    from policy.policy_file import DIGEST_KEY

    files = {
        name: torch.load(run / name, weights_only=False)
        for name in ("best_actor.pt", "final_actor.pt", "checkpoint.pt")
    }
    for name in ("best_actor.pt", "final_actor.pt"):
        # A policy file's digest covers its command and commit too: left out as they are.
        files[name].pop(DIGEST_KEY, None)
    episodes = _csv_without(run / "episodes.csv", {"wall_s"})
    return {
        "sha256": _hash({**files, "episodes": episodes}),
        # What was learned and what happened, apart from the files' other contents.
        "actors_sha256": _hash(
            [files[name]["actor"] for name in ("best_actor.pt", "final_actor.pt")]
        ),
        "episodes_sha256": _hash(episodes),
        "episodes": len(episodes) - 1,
        "last": dict(zip(episodes[0], episodes[-1], strict=True)),
    }


TRAIN_RUNS: dict[str, list[str]] = {
    "train-terrestrial-fast": [
        "--robot", "terrestrial", "--eta", "2", "--seed", "3", "--steps", "26000",
    ],
    "train-aerial-fast": [
        "--robot", "aerial", "--eta", "4", "--seed", "1", "--steps", "2500",
        "--preset", "aerial-fujimoto",
    ],
    "train-aerial-full": [
        "--robot", "aerial", "--eta", "2", "--seed", "2", "--steps", "1300",
        "--preset", "aerial-fujimoto", "--fidelity", "full",
    ],
    "train-terrestrial-full": [
        "--robot", "terrestrial", "--eta", "8", "--seed", "4", "--steps", "700",
        "--fidelity", "full",
    ],
}  # fmt: skip


def _train(name: str, work: Path) -> dict[str, Any]:
    out = work / name
    _run(["train", *TRAIN_RUNS[name], "--threads", "1", "--out", name], work)
    return _run_dir(out)


def _reproduce(work: Path) -> dict[str, Any]:
    out = work / "study"
    options = ["--budget", "tiny", "--seeds", "1", "--jobs", "1", "--no-progress"]
    options += ["--protocol", "navstack"]
    _run(["reproduce", *options, "--out", out.name], work)
    tables = {p.name: p.read_text() for p in sorted((out / "tables").glob("*.csv"))}
    study = json.loads((out / "study.json").read_text())
    runs = {p.parent.name: _run_dir(p.parent) for p in sorted(out.glob("runs/*/episodes.csv"))}
    return {
        "sha256": _hash({"tables": tables, "study": study, "runs": runs}),
        "tables_sha256": _hash(tables),
        "runs": len(runs),
    }


EVALS: dict[str, list[str]] = {
    "eval-aerial-fast": ["--policy", "aerial", "--episodes", "20", "--world", "aerial-unknown"],
    "eval-terrestrial-fast": ["--policy", "terrestrial", "--episodes", "20"],
    "eval-aerial-full": ["--policy", "aerial", "--episodes", "3", "--fidelity", "full"],
    "eval-terrestrial-full": [
        "--policy", "terrestrial", "--episodes", "3", "--fidelity", "full",
        "--world", "terrestrial-unknown",
    ],
}  # fmt: skip


def _eval(name: str, work: Path) -> dict[str, Any]:
    import numpy as np

    out = work / name
    _run(["eval", *EVALS[name], "--out", name], work)
    report = json.loads((out / "eval.json").read_text())
    with np.load(out / "trajectories.npz") as npz:
        trajectories = {key: npz[key] for key in npz.files}
    return {
        "sha256": _hash({"report": report, "trajectories": trajectories}),
        "successes": f"{report['successes']}/{report['episodes']}",
    }


# --- the scripted SITL session -----------------------------------------------------------


class _Wire:
    """The peer's side: packs its messages and reads the vehicle's frames back."""

    def __init__(self) -> None:
        from autopilot.mavlink import mavlink

        self.buffer = bytearray()
        self.mav = mavlink.MAVLink(self, srcSystem=255, srcComponent=190)
        self.reader = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.reader.robust_parsing = True

    def write(self, frame: bytes) -> None:
        self.buffer += frame

    def pack(self, message: Any) -> bytes:
        self.buffer.clear()
        self.mav.send(message)
        return bytes(self.buffer)


Script = Callable[[Any, float, list[Any]], list[Any]]


def _session(
    vehicle_kind: str, world: str, start: tuple[float, float], script: Script, seconds: float
) -> dict[str, Any]:
    """Serve a vehicle for ``seconds`` of sim time; ``script(mav, t, heard)`` gives the peer's
    messages at each 10 ms tick from what it heard from the vehicle since the last one."""
    from autopilot.mavlink.framing import decode_datagram
    from autopilot.modes import VehicleKind
    from sitl.server import SitlServer, UdpEndpoint
    from sitl.vehicle import SimulatedVehicle, VehicleConfig
    from sitl.world import load_world

    with tempfile.TemporaryDirectory() as params_dir:
        vehicle = SimulatedVehicle(
            VehicleConfig(VehicleKind(vehicle_kind), load_world(world), seed=7,
                          start_ned=start, params_path=Path(params_dir) / "params.json")
        )  # fmt: skip
        endpoint = UdpEndpoint("ground station", ("127.0.0.1", 0), ("127.0.0.1", 9))
        server = SitlServer(vehicle, instance=SYSID - 1, endpoints=[endpoint], speedup=None)
        link = server.links[0]
        sent: list[tuple[int, bytes]] = []
        link.transmit = lambda frame: sent.append((vehicle.clock.now_us, frame))  # type: ignore[method-assign]
        wire = _Wire()
        heard_upto = 0
        try:
            while vehicle.clock.now_s < seconds:
                for _ in range(5):
                    vehicle.step()
                heard: list[Any] = []
                for _, frame in sent[heard_upto:]:
                    heard.extend(wire.reader.parse_buffer(frame) or [])
                heard_upto = len(sent)
                for message in script(wire.mav, vehicle.clock.now_s, heard):
                    for received in decode_datagram(link.mav, wire.pack(message)):
                        for answer in server.handle(received):
                            link.send(answer)
                server._tick()
        finally:
            server.close()
        h = hashlib.sha256()
        for time_us, frame in sent:
            h.update(time_us.to_bytes(8, "little") + frame)
        truth = vehicle.truth
        return {
            "sha256": h.hexdigest(),
            "frames": len(sent),
            "end_position_ned": [round(float(x), 3) for x in truth.position_ned],
        }


def _every(t: float, period: float) -> bool:
    """True on the tick at which a ``period`` boundary is crossed."""
    return math.floor(t / period + 1e-9) != math.floor((t - 0.01) / period + 1e-9)


def _at(t: float, when: float) -> bool:
    return when <= t < when + 0.01 - 1e-9


def _ground_station(mav: Any, t: float) -> list[Any]:
    """A ground station's 1 Hz heartbeat."""
    from autopilot.mavlink import mavlink

    if not _every(t, 1.0):
        return []
    return [mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)]


def _copter_script(mav: Any, t: float, heard: list[Any]) -> list[Any]:
    from autopilot.mavlink import mavlink

    nan = math.nan
    out = _ground_station(mav, t)
    if _at(t, 0.5):
        out.append(mav.param_request_list_encode(SYSID, 1))
    if _at(t, 10.0):
        out.append(mav.command_long_encode(SYSID, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
    if _at(t, 10.5):
        out.append(mav.command_long_encode(SYSID, 1, 22, 0, nan, nan, nan, nan, nan, nan, nan))
    if 18.0 <= t < 32.0 and _every(t, 0.05):
        vn = 0.8 if t < 25.0 else -0.3
        out.append(mav.set_position_target_local_ned_encode(
            int(t * 1000), SYSID, 1, mavlink.MAV_FRAME_LOCAL_NED, 0x05C7,
            0, 0, 0, vn, 0.1, -0.1, 0, 0, 0, 0, 0.2,
        ))  # fmt: skip
    if _at(t, 19.0):
        custom = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        out.append(mav.command_long_encode(SYSID, 1, 176, 0, custom, 6, 0, 0, 0, 0, 0))
    if _at(t, 32.0):
        out.append(mav.command_long_encode(SYSID, 1, 21, 0, 0, 0, 0, nan, nan, nan, 0))
    return out


class _RoverScript:
    """Uploads a three-item mission when asked for each item, then flies it."""

    def __init__(self) -> None:
        import numpy as np

        from autopilot.geodesy import GeoReference

        geo = GeoReference()
        waypoints_ne = ((1.5, 1.2), (-1.0, 1.5), (-1.2, -1.0))
        self.items = [geo.to_geodetic(np.array([n, e, 0.0])) for n, e in waypoints_ne]

    def __call__(self, mav: Any, t: float, heard: list[Any]) -> list[Any]:
        from autopilot.mavlink import mavlink

        out = _ground_station(mav, t)
        if _at(t, 8.0):
            out.append(mav.mission_count_encode(SYSID, 1, len(self.items), 0))
        for message in heard:
            if message.get_type() == "MISSION_REQUEST_INT":
                lat, lon, _ = self.items[message.seq]
                out.append(mav.mission_item_int_encode(
                    SYSID, 1, message.seq, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 16,
                    int(message.seq == 0), 1, 0, 0.2, 0, math.nan,
                    round(lat * 1e7), round(lon * 1e7), 0.0, 0,
                ))  # fmt: skip
        if _at(t, 10.0):
            out.append(mav.command_long_encode(SYSID, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
        if _at(t, 10.5):
            out.append(mav.command_long_encode(SYSID, 1, 300, 0, 0, 2, 0, 0, 0, 0, 0))
        return out


def _sitl_copter(work: Path) -> dict[str, Any]:
    return _session("copter", "aerial-train", (-3.5, 0.0), _copter_script, 45.0)


def _sitl_rover(work: Path) -> dict[str, Any]:
    return _session("rover", "terrestrial-train", (1.5, -1.5), _RoverScript(), 60.0)


def entries() -> Iterator[tuple[str, Callable[[Path], dict[str, Any]]]]:
    for name in TRAIN_RUNS:
        yield name, functools.partial(_train, name)
    yield "reproduce-tiny", _reproduce
    for name in EVALS:
        yield name, functools.partial(_eval, name)
    yield "sitl-copter", _sitl_copter
    yield "sitl-rover", _sitl_rover


def compare(a: dict[str, Any], b: dict[str, Any]) -> int:
    """Print which entries are the same; for one that differs, which of its parts do
    (an entry may hash its whole files and, apart, what they hold that was computed)."""
    differ = 0
    for name in sorted(set(a) | set(b)):
        same = name in a and name in b and a[name]["sha256"] == b[name]["sha256"]
        differ += not same
        parts = ""
        if not same and name in a and name in b:
            keys = sorted(k for k in a[name] if k.endswith("_sha256") and k in b[name])
            parts = ", ".join(
                f"{k.removesuffix('_sha256')} {'same' if a[name][k] == b[name][k] else 'differ'}"
                for k in keys
            )
        print(f"{'same  ' if same else 'DIFFER'} {name}" + (f" ({parts})" if parts else ""))
    return 1 if differ else 0


def main() -> int:
    sys.path.insert(0, str(REPO))  # the in-process sessions too run this checkout's code
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, help="write the fingerprints here (JSON)")
    parser.add_argument("--only", nargs="*", help="entries to run (default: all)")
    parser.add_argument("--compare", nargs=2, type=Path, metavar=("A", "B"))
    args = parser.parse_args()
    if args.compare:
        a, b = (json.loads(p.read_text()) for p in args.compare)
        return compare(a, b)
    results: dict[str, Any] = {}
    # The runs are given relative output paths, so where they run leaves no trace.
    work = Path(tempfile.mkdtemp(prefix="navstack-fingerprint-"))
    for name, make in entries():
        if args.only and name not in args.only:
            continue
        results[name] = make(work)
        print(name, json.dumps(results[name]), flush=True)
    shutil.rmtree(work)
    if args.out:
        args.out.write_text(json.dumps(results, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
