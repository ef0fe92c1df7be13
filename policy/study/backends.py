"""How a study's runs are run: a process pool on this machine, or Ray tasks.

The runs of one robot train together, their learning steps batched in one
:class:`policy.td3.TD3Batch` (:func:`policy.train.train_group`; each run is still the run
``navstack train`` makes alone), in groups no larger than keeps every worker busy
(:func:`group_runs`). ``local`` is a process pool (spawn context, one group per worker at
a time, one torch thread each); ``ray`` is one Ray task per group (``address="auto"`` or
``"HOST:PORT"`` joins a running cluster, whose nodes must all see the study directory at
the same path; without an address a local Ray instance is started and stopped).

A backend runs ``work`` (:func:`policy.study.run.run_group`) on each group and reports
every run of it to ``on_done``, with its summary or the exception that ended the group.
"""

from __future__ import annotations

import ipaddress
import os
from collections.abc import Callable, Sequence
from typing import Any, Literal

from navstack.lifetime import end_with_parent
from policy.study.plan import RunSpec

Backend = Literal["local", "ray"]
BACKENDS: tuple[Backend, ...] = ("local", "ray")

Work = Callable[[Sequence[RunSpec]], list[dict[str, Any]]]
"""Trains and evaluates one group of runs; returns their summaries, in order."""
OnDone = Callable[[RunSpec, dict[str, Any] | None, BaseException | None], None]
"""Called once per run: its summary, or the exception that ended its group."""


def _cost(group: Sequence[RunSpec]) -> int:
    return sum(spec.cost for spec in group)


def group_runs(specs: Sequence[RunSpec], workers: int) -> list[list[RunSpec]]:
    """The runs in groups of one robot (one batched learner each) for ``workers`` at once,
    longest first.

    A robot's runs start as one group; a group worth more than a worker's share of all
    the work is halved, again until none is or it holds one run, so that one long group
    does not keep one worker busy while the others idle: at the paper's budget on two
    workers the terrestrial group, five times the aerial one, becomes three runs of their
    own. Batching a group saves less than a parallel worker gives.
    """
    by_robot: dict[str, list[RunSpec]] = {}
    for spec in specs:
        by_robot.setdefault(spec.settings.robot, []).append(spec)
    groups = list(by_robot.values())
    share = _cost(specs) / max(1, workers)
    while too_big := [g for g in groups if len(g) > 1 and _cost(g) > share]:
        group = max(too_big, key=_cost)
        i, half = groups.index(group), (len(group) + 1) // 2
        groups[i : i + 1] = [group[:half], group[half:]]  # in place: η order among equals
    return sorted(groups, key=lambda group: -_cost(group))


def _report(
    group: Sequence[RunSpec], result: Any, exc: BaseException | None, on_done: OnDone
) -> None:
    """Each run of a finished group to ``on_done``: its summary, or the group's error."""
    for k, spec in enumerate(group):
        on_done(spec, None if exc is not None else result[k], exc)


def run_local(work: Work, specs: Sequence[RunSpec], jobs: int | None, on_done: OnDone) -> None:
    """``work`` on each group of ``specs`` in a pool of ``jobs`` worker processes at most
    (``None``: one per core), longest group first."""
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait

    cores = jobs or os.cpu_count() or 1
    groups = group_runs(specs, cores)
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(
        max_workers=min(cores, len(groups)),
        mp_context=context,
        initializer=end_with_parent,  # a killed study takes its workers with it
        initargs=(os.getpid(),),
    ) as pool:
        futures: dict[Future[list[dict[str, Any]]], list[RunSpec]] = {
            pool.submit(work, group): group for group in groups
        }
        pending = set(futures)
        try:
            while pending:
                finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                for future in finished:
                    exc = future.exception()
                    _report(futures[future], None if exc else future.result(), exc, on_done)
        except BaseException:
            pool.shutdown(wait=False, cancel_futures=True)
            raise


def _is_loopback(address: str) -> bool:
    """Whether a Ray ``HOST:PORT`` address names this machine's loopback interface."""
    host = address.rsplit(":", 1)[0].strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def run_ray(
    work: Work,
    specs: Sequence[RunSpec],
    jobs: int | None,
    address: str | None,
    on_done: OnDone,
) -> None:
    """``work`` on each group of ``specs`` as one Ray task, on the cluster at ``address``
    (``None``: a local Ray instance of ``jobs`` CPUs, or one per core, started and
    stopped here); groups sized for ``jobs`` tasks at once (``None``: the cluster's
    CPUs)."""
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # no usage reports
    if not address:
        # Ray nices its workers to 15; on a machine shared with other jobs that starves
        # the runs (two tiny runs: 140 s instead of 20 s here), and the runs are the
        # work. Read by the raylet ray.init starts.
        os.environ.setdefault("RAY_worker_niceness", "0")
    loopback = not address or _is_loopback(address)
    if loopback:
        # One machine, no cluster: every Ray socket on 127.0.0.1 (otherwise Ray binds the
        # address other hosts would reach it by, even when told 127.0.0.1, and rewrites
        # a 127.0.0.1 head address to that one, where a loopback head is not). The
        # processes ray.init starts read it from their environment.
        os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
    import ray
    from ray._private import ray_constants

    if loopback and os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] == "0":
        # This process read it when it first imported ray, which may have been before the
        # line above (a caller that imported ray itself): its copy decides which address
        # the driver gives the head.
        ray_constants.ENABLE_RAY_CLUSTER = False

    started_here = False
    if not ray.is_initialized():
        if address:
            ray.init(address=address)
        else:
            ray.init(
                address="local",
                num_cpus=jobs or os.cpu_count() or 1,
                include_dashboard=False,
                _node_ip_address="127.0.0.1",
            )
        started_here = True
    try:
        task = ray.remote(num_cpus=1, max_retries=0)(work)
        cpus = jobs or int(ray.cluster_resources().get("CPU", 1))
        refs = {task.remote(group): group for group in group_runs(specs, cpus)}
        pending = list(refs)
        while pending:
            finished, pending = ray.wait(pending, num_returns=1)
            for ref in finished:
                try:
                    summaries = ray.get(ref)
                except Exception as exc:
                    _report(refs[ref], None, exc, on_done)
                else:
                    _report(refs[ref], summaries, None, on_done)
    finally:
        if started_here:
            ray.shutdown()
