"""A fleet's logs on Ray: each file is one task, the merge and the catalog commit stay with the caller.

The driver keeps a bounded window of tasks in flight and takes their results in the order the files were given,
so the version is byte for byte the serial ingest's, however the cluster schedules. Ray retries a task whose worker
died (``retries``); a task that still fails, or raises, stops the ingest before anything is committed (the catalog
writes to a temporary folder and renames only at the end). Every node needs rwmu installed and the files at the
same paths (shared storage): the tasks read them by path, only the decoded episodes travel.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterator
from pathlib import Path

from rwmu_data.errors import IngestError
from rwmu_data.profile import Profile


def read_logs_on_ray(paths: list[Path], profile: Profile, config, *, address: str = "local", workers: int = 1,
                     retries: int = 3, read: Callable | None = None) -> Iterator[tuple[list, object]]:
    """``read_log`` of each path as a Ray task, yielded in the order of ``paths``.

    Args:
        address: "local" starts a cluster on this machine with ``workers`` CPUs (stopped at the end); "auto" or
            "ray://HOST:PORT" connects to a running one.
        retries: how often Ray reruns a task whose worker process died.
        read: the per-file function (default ``rwmu_data.ingest.read_log``); tests pass one that kills its worker.
    """
    try:
        import ray
    except ImportError:
        raise IngestError("ingest on Ray needs the optional extra: pip install 'rwmu[ray]' (or drop --ray)") from None
    from ray.exceptions import RayError, RayTaskError

    if read is None:
        from rwmu_data.ingest import read_log as read
    started = not ray.is_initialized()
    if started:
        try:
            if address == "local":
                ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False, configure_logging=False)
            else:
                ray.init(address=address, log_to_driver=False, configure_logging=False)
        except (ConnectionError, RuntimeError, ValueError) as e:
            raise IngestError(f"--ray {address}: cannot start or reach the Ray cluster ({type(e).__name__}: "
                              f"{str(e).splitlines()[0] if str(e) else 'no message'}); give local, auto with a "
                              "running cluster (ray start --head), or ray://HOST:PORT") from None
    try:
        task = ray.remote(num_cpus=1, max_retries=retries)(read)
        window = 2 * max(1, int(ray.cluster_resources().get("CPU", workers)))
        profile_ref, config_ref = ray.put(profile), ray.put(config)
        pending: deque = deque()
        todo = iter(paths)
        for p in todo:
            pending.append((p, task.remote(p, profile_ref, config_ref)))
            if len(pending) >= window:
                break
        while pending:
            p, ref = pending.popleft()
            try:
                result = ray.get(ref)
            except RayTaskError as e:  # the task raised: the file's own error, as a serial ingest gives it
                cause = e.cause if isinstance(e.cause, BaseException) else None
                raise (cause or IngestError(f"{p}: {e}")) from None
            except RayError as e:  # the worker died more often than `retries`, or the cluster went away
                raise IngestError(f"{p}: the Ray task decoding it failed ({type(e).__name__}) after {retries} "
                                  "retries; nothing was written") from None
            nxt = next(todo, None)
            if nxt is not None:
                pending.append((nxt, task.remote(nxt, profile_ref, config_ref)))
            yield result
    finally:
        if started:
            ray.shutdown()
