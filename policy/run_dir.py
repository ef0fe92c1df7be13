"""A training run's directory (:mod:`policy.train`): what it holds, whether a new run may
start in it, whether it holds a run to resume with the same settings, its CSV cut back to
a checkpoint, and Ctrl-C taken where it leaves the directory to resume from its last
checkpoint. Each check refuses before anything in the directory changes."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import signal
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from policy.train import TrainSettings

CHECKPOINT_NAME = "checkpoint.pt"
RUN_FILES = ("settings.json", "episodes.csv", CHECKPOINT_NAME, "best_actor.pt",
             "final_actor.pt", "tensorboard")  # fmt: skip
"""What a run directory holds (:mod:`policy.train`): a new run starts where none is."""
BUDGET_SETTINGS = {"episodes", "steps", "threads"}
"""The settings a resumed run may change: its budget and its thread count."""


def check_resumable(out_dir: Path) -> None:
    """Refuse (ValueError) to resume ``out_dir`` unless it holds a run to resume: the
    directory, its ``settings.json`` and its checkpoint."""
    if not out_dir.exists():
        raise ValueError(f"--resume {out_dir}: no such directory (start a run with --out)")
    if not out_dir.is_dir():
        raise ValueError(f"--resume {out_dir}: not a directory")
    for name in ("settings.json", CHECKPOINT_NAME):
        if not (out_dir / name).is_file():
            raise ValueError(f"--resume {out_dir}: no {name}, so no run to resume there")


def check_new_run(out_dir: Path) -> None:
    """Refuse a directory a new run cannot start in: a file, or one holding a run's files."""
    if out_dir.exists() and not out_dir.is_dir():
        raise FileExistsError(f"{out_dir} is a file, not a run directory")
    held = sorted(name for name in RUN_FILES if (out_dir / name).exists())
    if held:
        raise FileExistsError(
            f"{out_dir} already holds a run ({', '.join(held)}): continue it with --resume, "
            "or choose another --out"
        )


def check_same_run(settings_path: Path, settings: TrainSettings) -> None:
    """Refuse (ValueError) to resume the run of ``settings_path`` with other settings than
    its own, :data:`BUDGET_SETTINGS` apart, or from a file that holds no run's settings."""
    try:
        saved = json.loads(settings_path.read_text())["settings"]
        if not isinstance(saved, dict):
            raise TypeError(type(saved).__name__)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{settings_path}: not a run's settings ({exc})") from None
    saved.setdefault("protocol", "navstack")  # a run from before protocols
    mine = json.loads(json.dumps(dataclasses.asdict(settings)))  # as the file holds it
    differing = sorted(k for k in mine if k not in BUDGET_SETTINGS and saved.get(k) != mine[k])
    if differing:
        raise ValueError(f"resume with other settings than the run's: {differing}")


def truncate_csv(path: Path, episodes: int) -> None:
    """Keep the header and the first ``episodes`` rows (those the checkpoint covers)."""
    if not path.exists():
        return
    lines = path.read_text().splitlines(keepends=True)
    path.write_text("".join(lines[: 1 + episodes]))


class TrainingInterrupted(KeyboardInterrupt):
    """Ctrl-C (SIGINT) stopped training; each run resumes from its last checkpoint.

    Attributes:
        checkpoints: the episode of each run's last checkpoint, in the order of the runs.
    """

    def __init__(self, checkpoints: list[int]) -> None:
        super().__init__(f"interrupted; runs resume from episodes {checkpoints}")
        self.checkpoints = checkpoints


@contextlib.contextmanager
def interrupt_between_steps() -> Iterator[Callable[[], bool]]:
    """Take Ctrl-C (SIGINT) as a request the training loop reads between steps, instead of
    a KeyboardInterrupt raised wherever the main thread is: one raised inside TensorBoard's
    writer leaves its queue miscounted (its thread never ends, or a ValueError follows).
    Outside the main thread, or where SIGINT has a handler of the caller's, SIGINT is left
    as it is (and the loop never sees a request)."""
    if (
        threading.current_thread() is not threading.main_thread()
        or signal.getsignal(signal.SIGINT) is not signal.default_int_handler
    ):
        yield lambda: False
        return
    requested = threading.Event()
    previous = signal.signal(signal.SIGINT, lambda signum, frame: requested.set())
    try:
        yield requested.is_set
    finally:
        signal.signal(signal.SIGINT, previous)
