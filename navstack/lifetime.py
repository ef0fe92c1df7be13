"""Helper processes that end with the process that started them.

A job that starts helper processes (the study's training workers, a `navstack sitl` for an
evaluation, a test or the demo) stops them on its way out. A SIGKILL, an out-of-memory
kill or a crash of the job runs none of that clean-up, and its helpers would go on
unseen: a worker training for hours, a SITL holding its ports and a core. On Linux the
kernel sends a process a signal when the thread that started it ends
(``prctl(PR_SET_PDEATHSIG)``), and :func:`end_with_parent` asks for SIGTERM, on which
every navstack process stops as it does on a ``kill``. Elsewhere the helpers outlive a
killed job as before.

A job asks that of a navstack command it starts by giving it :func:`child_environment`;
the command honours it when it starts (:func:`honour_parent_request`).
"""

from __future__ import annotations

import os
import signal
import sys

PARENT_PID_VARIABLE = "NAVSTACK_END_WITH_PARENT"
"""The environment variable through which a job asks a navstack command it starts to end
with it: the job's process id."""


def end_with_parent(parent_pid: int) -> None:
    """On Linux, have the kernel send this process SIGTERM when its parent, ``parent_pid``,
    dies (exit at once if it already has); elsewhere nothing."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes

    pr_set_pdeathsig = 1  # <linux/prctl.h>
    ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, signal.SIGTERM)
    if os.getppid() != parent_pid:  # the parent died before prctl took effect
        os._exit(1)


def child_environment() -> dict[str, str]:
    """This process's environment, asking the navstack command started with it to end with
    this process."""
    return {**os.environ, PARENT_PID_VARIABLE: str(os.getpid())}


def honour_parent_request() -> None:
    """If the process that started this one asked (:func:`child_environment`), end with
    it. The request is for this process only: the variable is removed, so that what this
    one starts does not inherit it."""
    requested = os.environ.pop(PARENT_PID_VARIABLE, None)
    if requested is not None and requested.isdigit():
        end_with_parent(int(requested))
