"""Ray backend: run independent tasks (benchmark episodes, training seeds) as Ray tasks.

This is the only module of ncbf-gym that imports Ray, and only inside its functions, so
``import ncbf_gym.experiments.distributed`` works without Ray and the default ``--backend local``
never loads it. Ray is the ``ray`` extra (``pip install "ncbf-gym[ray]"``).

:func:`run_tasks` submits one Ray task per item (``@ray.remote`` with ``max_retries`` and
``retry_exceptions``: a task that raises or whose worker dies is run again), collects the
results as they finish (``ray.wait``, with a tqdm bar) and returns them in submission
order. A task that still fails after its retries becomes a :class:`TaskFailure` in
:attr:`TaskRun.failures`; every other result is kept.

Where it runs:

* ``address=None``: a fresh local Ray instance with ``num_cpus`` CPUs (no dashboard),
  shut down again at the end;
* ``address="auto"`` (or ``"HOST:PORT"``): the running cluster that ``ray start --head``
  started (this machine is one of its nodes);
* ``address="ray://HOST:10001"``: a remote cluster through Ray Client.

If Ray is already initialised in this process (``ray.init`` was called by the caller),
that instance is used as it is and left running.

Every node of a cluster needs ncbf-gym (same version) and its dependencies installed: the
tasks import it by name.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from ncbf_gym.errors import ConfigError

__all__ = [
    "BACKENDS",
    "DEFAULT_MAX_RETRIES",
    "TaskFailure",
    "TaskRun",
    "check_backend",
    "import_ray",
    "run_tasks",
]

logger = logging.getLogger(__name__)

BACKENDS = ("local", "ray")
"""Execution backends of ``ncbf-gym benchmark`` and ``ncbf-gym train``."""
DEFAULT_MAX_RETRIES = 2
"""Retries of a failed task (so at most three attempts)."""
RAY_INSTALL_HINT = 'pip install "ncbf-gym[ray]"'


@dataclasses.dataclass(frozen=True)
class TaskFailure:
    """A task that failed on every attempt.

    Attributes:
        index: Position of the task in the submitted list.
        key: What the task was (e.g. ``agent``, ``filter``, ``scenario``, ``seed``).
        error: Type name of the exception (the task's own, or Ray's for a dead worker).
        message: First line of the exception's message.
        attempts: Attempts made (``max_retries + 1``).
    """

    index: int
    key: dict[str, Any]
    error: str
    message: str
    attempts: int

    def to_dict(self) -> dict[str, Any]:
        """The failure as a JSON-ready dict."""
        return dataclasses.asdict(self)

    def describe(self) -> str:
        """One line: the key, the error and the attempts."""
        key = ", ".join(f"{k}={v}" for k, v in self.key.items()) or f"task {self.index}"
        return f"{key}: {self.error}: {self.message} (after {self.attempts} attempts)"


@dataclasses.dataclass
class TaskRun:
    """What :func:`run_tasks` returns.

    Attributes:
        results: One entry per task, in submission order; ``None`` for a failed task.
        failures: The tasks that failed on every attempt, in submission order.
        address: Address of the Ray cluster that ran them.
        cpus: CPUs of that cluster.
    """

    results: list[Any]
    failures: list[TaskFailure]
    address: str
    cpus: float


def check_backend(backend: str, address: str | None = None) -> str:
    """Validate a backend name and its address.

    Raises:
        ConfigError: An unknown backend (the message lists the valid ones), or an address
            with the local backend.
    """
    if backend not in BACKENDS:
        raise ConfigError(f"unknown backend {backend!r}; valid choices are {list(BACKENDS)}")
    if address is not None and backend != "ray":
        raise ConfigError(
            f"--address {address!r} is only used with --backend ray (backend is {backend!r})"
        )
    if address is not None and not address.strip():
        raise ConfigError(
            f"--address {address!r} is invalid: expected 'auto', 'HOST:PORT' or 'ray://HOST:PORT'"
        )
    return backend


def import_ray():
    """Import Ray, or say what to install.

    Raises:
        ConfigError: Ray is not installed.
    """
    try:
        import ray
    except ImportError as exc:
        raise ConfigError(
            f"--backend ray needs Ray, which is not installed: {RAY_INSTALL_HINT} "
            "(or use --backend local)"
        ) from exc
    return ray


def _connect(ray, address: str | None, num_cpus: int | None) -> bool:
    """Initialise Ray; return whether this call started it (and must shut it down)."""
    if ray.is_initialized():
        logger.info("using the Ray instance already initialised in this process")
        return False
    quiet = {"logging_level": logging.WARNING}
    try:
        if address is None:
            ray.init(
                address="local",
                num_cpus=num_cpus,
                include_dashboard=False,
                log_to_driver=False,
                **quiet,
            )
        elif "://" in address:  # Ray Client: only what it accepts
            ray.init(address=address, **quiet)
        else:
            ray.init(address=address, log_to_driver=False, **quiet)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        where = "a local Ray instance" if address is None else f"the Ray cluster at {address!r}"
        raise ConfigError(
            f"could not start or join {where}: {exc}. To join a cluster, start it first "
            "(`ray start --head` on one machine) and pass --address auto on a node of it "
            "or --address ray://HEAD:10001 from elsewhere"
        ) from exc
    return True


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else repr(exc)


def _failure(ray, exc: Exception, index: int, key: Mapping[str, Any], attempts: int):
    if isinstance(exc, ray.exceptions.RayTaskError) and exc.cause is not None:
        cause: BaseException = exc.cause
    else:
        cause = exc
    return TaskFailure(index, dict(key), type(cause).__name__, _first_line(cause), attempts)


def run_tasks(
    fn: Callable[..., Any],
    tasks: Sequence[Sequence[Any]],
    *,
    keys: Sequence[Mapping[str, Any]] | None = None,
    address: str | None = None,
    num_cpus: int | None = None,
    max_retries: int = DEFAULT_MAX_RETRIES,
    progress: bool | None = None,
    desc: str = "ray",
    unit: str = "task",
) -> TaskRun:
    """Run ``fn(*args)`` for every ``args`` in ``tasks``, one Ray task each.

    Args:
        fn: A picklable function (a module-level function of an installed package); it
            runs on the workers, its return value travels back to this process.
        tasks: Positional arguments of each call.
        keys: Per task, what to call it in a :class:`TaskFailure` (default: nothing).
        address: ``None`` (start a local instance), ``"auto"``, ``"HOST:PORT"`` or
            ``"ray://HOST:PORT"``.
        num_cpus: CPUs of a local instance (``None``: all of this machine's); ignored
            when joining a cluster.
        max_retries: Times a failed task is run again (exception or dead worker).
        progress: Show a tqdm bar as tasks finish (``None``: only on a TTY).
        desc: Label of the bar.
        unit: Unit of the bar.

    Returns:
        A :class:`TaskRun`: results in the order of ``tasks``, and the failures.

    Raises:
        ConfigError: Ray is not installed, the cluster cannot be reached, or a bad
            ``max_retries``.
    """
    from tqdm.auto import tqdm

    if not isinstance(max_retries, int) or isinstance(max_retries, bool) or max_retries < 0:
        raise ConfigError(f"max_retries={max_retries!r} is invalid: expected an integer >= 0")
    if keys is not None and len(keys) != len(tasks):
        raise ConfigError(f"keys has {len(keys)} entries: expected one per task ({len(tasks)})")
    ray = import_ray()
    started = _connect(ray, address, num_cpus)
    refs: list[Any] = []
    pending: list[Any] = []
    try:
        cpus = float(ray.cluster_resources().get("CPU", 0.0))
        where = ray.get_runtime_context().gcs_address
        logger.info(
            "ray: %d %s(s) on %s (%g CPUs), up to %d retries each",
            len(tasks),
            unit,
            where,
            cpus,
            max_retries,
        )
        remote = ray.remote(num_cpus=1, max_retries=max_retries, retry_exceptions=True)(fn)
        refs = [remote.remote(*args) for args in tasks]
        position = {ref: i for i, ref in enumerate(refs)}
        results: list[Any] = [None] * len(refs)
        failed: dict[int, TaskFailure] = {}
        pending = list(refs)
        disable = None if progress is None else not progress
        with tqdm(total=len(refs), unit=unit, desc=desc, disable=disable) as bar:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                if pending:  # collect everything else that is ready too, without waiting
                    more, pending = ray.wait(pending, num_returns=len(pending), timeout=0)
                    done += more
                for ref in done:
                    i = position[ref]
                    try:
                        results[i] = ray.get(ref)
                    except ray.exceptions.RayError as exc:
                        key = keys[i] if keys is not None else {}
                        failed[i] = _failure(ray, exc, i, key, max_retries + 1)
                        logger.warning("ray: task failed: %s", failed[i].describe())
                bar.update(len(done))
    except BaseException:
        if pending and not started:  # leave the cluster free for others
            for ref in pending:
                ray.cancel(ref)
        raise
    finally:
        if started:
            ray.shutdown()
    failures = [failed[i] for i in sorted(failed)]
    return TaskRun(results=results, failures=failures, address=str(where), cpus=cpus)
