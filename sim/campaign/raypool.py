"""The autonomy campaign's missions as Ray tasks: ``asv campaign run --ray ADDRESS`` (issue 25).

:class:`RayExecutor` is a :class:`concurrent.futures.Executor`: each ``submit`` becomes one
Ray remote task asking ``cpus_per_task`` logical CPUs (default 2, what one mission's stack
needs), and returns a plain :class:`concurrent.futures.Future` that completes when the
task's result comes back, so :func:`sim.campaign.runner.run_campaign` streams the records
into ``results.jsonl`` exactly as with its local process pool. Ray retries a task whose
worker or node died (its default, up to 3 times); an exception the task itself raises is
the future's exception (the default mission task, :func:`sim.campaign.runner._task`,
returns an ``error`` record instead of raising).

``address`` is what ``ray.init(address=...)`` takes: ``"auto"`` (the cluster this machine
is part of), ``"host:6379"`` (a cluster's head) or ``"ray://host:10001"`` (Ray Client), or
``"local"``: start a single-node instance on this machine, bound to the loopback address
only (every Ray process listens on 127.0.0.1, no dashboard), with ``num_cpus`` logical
CPUs (default the machine's cores, at least ``cpus_per_task``). Ray is started, or
connected to, on first use (``with`` or the first ``submit``) unless this process already
has it initialised; :meth:`RayExecutor.shutdown` shuts down only what this executor
started. Leaving the ``with`` block by an exception cancels the tasks still pending.
Workers import the project as installed (``pip install -e '.[sim,ray]'`` on every node of a
cluster, the same Python and paths); no runtime environment is shipped.

Privacy: Ray's usage-stats reporting is always disabled in this process and what it
starts (``RAY_USAGE_STATS_ENABLED=0``, set before Ray is imported; Ray reads it on every
check); a cluster started elsewhere follows its own setting (``ray start
--disable-usage-stats``). For ``"local"`` the node address is the loopback one
(``_node_ip_address="127.0.0.1"`` with Ray's own single-machine switch,
``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0``, without which Ray resolves 127.0.0.1 to the
machine's outward address); the started instance is refused (shut down, RuntimeError)
if its node address is not a loopback one.

Ray is an optional extra (``pip install 'asv-nav[ray]'``): it is imported only here, when a
RayExecutor is made; without it :class:`RayMissingError` says so in one line.
"""

from __future__ import annotations

import ipaddress
import math
import os
import threading
from collections.abc import Callable
from concurrent.futures import CancelledError, Executor, Future, InvalidStateError
from concurrent.futures import wait as wait_all
from functools import partial
from typing import Any

RAY_HINT = "--ray needs the optional extra: pip install 'asv-nav[ray]'"
USAGE_STATS_ENV = "RAY_USAGE_STATS_ENABLED"
SINGLE_MACHINE_ENV = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"
"""Ray's switch (read when Ray is imported) that, at 0, makes a node's address the loopback
one; named for the platforms where it is the default."""


class RayMissingError(ImportError):
    """Ray is not installed (the message is the one-line install hint)."""


def import_ray() -> Any:
    """The ``ray`` module, usage stats disabled first; RayMissingError without it."""
    os.environ[USAGE_STATS_ENV] = "0"
    try:
        import ray
    except ImportError as e:
        raise RayMissingError(RAY_HINT) from e
    return ray


def _is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return host == "localhost"


class RayExecutor(Executor):
    """Run each submitted call as a Ray task of ``cpus_per_task`` CPUs (module docstring).

    ``num_cpus`` and ``temp_dir`` (Ray's session folder, absolute and short: it holds Unix
    sockets) apply to ``"local"`` only."""

    def __init__(
        self,
        address: str,
        cpus_per_task: float = 2.0,
        *,
        num_cpus: int | None = None,
        temp_dir: str | None = None,
    ) -> None:
        if not address:
            raise ValueError("a Ray address is needed: auto, host:port, ray://host:port, local")
        if not cpus_per_task > 0:
            raise ValueError(f"cpus_per_task must be > 0, got {cpus_per_task}")
        self.address = address
        self.cpus_per_task = float(cpus_per_task)
        self.num_cpus = num_cpus
        self.temp_dir = temp_dir
        self._local = address == "local"
        self._saved_env: dict[str, str | None] = {}
        self._ray = import_ray()
        self._started = False
        self._saved_flag: bool | None = None
        self._lock = threading.Lock()
        self._shutdown = False
        self._remotes: dict[Callable[..., Any], Any] = {}
        self._pending: dict[Future, Any] = {}

    def _set_env(self, key: str, value: str) -> None:
        self._saved_env.setdefault(key, os.environ.get(key))
        os.environ[key] = value

    def _restore_env(self) -> None:
        for key, value in self._saved_env.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
        self._saved_env.clear()

    def _start(self) -> Any:
        """Initialise Ray unless this process has it already (the lock held)."""
        ray = self._ray
        if ray.is_initialized():
            return ray
        if not self._local:
            ray.init(address=self.address)
            self._started = True
            return ray
        # The processes Ray starts read the switch from the environment; this one read it
        # when Ray was imported, so it is set on the module too (restored by shutdown).
        self._set_env(SINGLE_MACHINE_ENV, "0")
        from ray._private import ray_constants

        self._saved_flag = ray_constants.ENABLE_RAY_CLUSTER
        ray_constants.ENABLE_RAY_CLUSTER = False
        cpus = self.num_cpus or max(os.cpu_count() or 1, math.ceil(self.cpus_per_task))
        try:
            ctx = ray.init(
                address="local",
                num_cpus=cpus,
                include_dashboard=False,
                _node_ip_address="127.0.0.1",
                _temp_dir=self.temp_dir,
            )
        except BaseException:
            self._stop_ray()  # puts the switch back
            raise
        self._started = True
        node_ip = str(ctx.address_info.get("node_ip_address", ""))
        if not _is_loopback(node_ip):
            self._stop_ray()
            raise RuntimeError(f"the local Ray instance is not on loopback (node {node_ip!r})")
        return ray

    def _stop_ray(self) -> None:
        if self._started:
            self._ray.shutdown()
            self._started = False
        if self._saved_flag is not None:
            from ray._private import ray_constants

            ray_constants.ENABLE_RAY_CLUSTER = self._saved_flag
            self._saved_flag = None
        self._restore_env()

    def __enter__(self) -> RayExecutor:
        with self._lock:
            if not self._shutdown:
                self._start()
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:  # noqa: ANN001
        # The loop that consumed the results failed: nobody waits for the rest.
        self.shutdown(wait=exc_type is None, cancel_futures=exc_type is not None)
        return False

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future:
        """``fn(*args, **kwargs)`` as a Ray task; ``fn`` must be importable by the workers
        (a module-level function of an installed module)."""
        with self._lock:
            if self._shutdown:
                raise RuntimeError("cannot schedule new futures after shutdown")
            ray = self._start()
            remote = self._remotes.get(fn)
            if remote is None:
                remote = self._remotes[fn] = ray.remote(num_cpus=self.cpus_per_task)(fn)
            ref = remote.remote(*args, **kwargs)
            out: Future = Future()
            self._pending[out] = ref
        out.add_done_callback(partial(self._on_done, ref))
        ref.future().add_done_callback(partial(self._settle, out))
        return out

    def _settle(self, out: Future, ray_future: Future) -> None:
        """Ray's future of the task is done: hand its outcome to ours."""
        try:
            exc = ray_future.exception()
            if exc is None:
                out.set_result(ray_future.result())
            else:
                out.set_exception(exc)
        except CancelledError:
            out.cancel()
        except InvalidStateError:  # ours was cancelled meanwhile
            pass

    def _on_done(self, ref: Any, out: Future) -> None:
        # Ray's callback thread: never our lock (a dict's pop is atomic as it is).
        self._pending.pop(out, None)
        if out.cancelled():  # Ray's own future does not cancel the task: say so to Ray
            try:
                # force: a running task's worker is killed. Ray's default, a KeyboardInterrupt
                # in the task, did not always end a task waiting in a loop (the CPUs stayed
                # held); a mission's stack follows its killed supervisor (PR_SET_PDEATHSIG).
                self._ray.cancel(ref, force=True)
            except Exception:  # noqa: BLE001 - already finished, or Ray is gone
                pass

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        """Stop taking tasks; ``cancel_futures`` cancels the pending ones (Ray kills
        a running task); ``wait`` waits for the others; then shuts Ray down if this
        executor started it (which ends what still runs: those futures are cancelled)."""
        with self._lock:
            if self._shutdown:
                return
            self._shutdown = True
            pending = list(self._pending)
        if cancel_futures:
            for f in pending:
                f.cancel()
        if wait:
            wait_all(pending)
        owned = self._started
        self._stop_ray()
        if owned:  # what was still running went with the instance
            for f in list(self._pending):
                f.cancel()
