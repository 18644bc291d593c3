"""Work on a Dask cluster: calls sent to workers, results back as they finish, faults told apart.

Dask distributed is optional (the ``cluster`` extra); nothing imports it until
a client is used. :func:`submit_all` is the driver's side: it keeps a bounded
window of calls in flight (so the driver holds a few results at a time,
whatever the number of calls) and yields each result as it arrives;
:class:`DaskExecutor` is it as a sweep's executor (``run_sweep(..., executor=...)``).

Faults, as Dask tells them apart:

- a worker that dies (killed, out of memory, its machine lost) loses the calls
  it held; the scheduler runs them again on another worker, and each call's
  result still comes back once (a call that kills its worker
  ``distributed.scheduler.allowed-failures`` + 1 times fails, as below);
- a call that raises fails at once, without a retry (a deterministic error
  would fail again); the others go on, and :class:`CallFailed` is raised after
  the last of them is back.

On the worker, :func:`remote_call` sets the process up once before its first
call (see :func:`configure_worker`) and measures the compile time of each call.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import os
import socket
import threading
import time
from collections.abc import Callable, Hashable, Iterable, Iterator, Sequence
from typing import Any, NamedTuple, TypeVar

import jax

from . import process
from ._version import __version__
from .programs import enable_compilation_cache

__all__ = [
    "CallFailed",
    "CallInfo",
    "ClusterError",
    "DASK_HINT",
    "DaskExecutor",
    "K",
    "PROBE_S",
    "RESIZE_S",
    "SCHEMES",
    "WINDOW_PER_THREAD",
    "WorkerConfig",
    "check_address",
    "configure_worker",
    "connect",
    "local_client",
    "probe_scheduler",
    "remote_call",
    "require_dask",
    "submit_all",
    "worker_threads",
]

K = TypeVar("K", bound=Hashable)
DASK_HINT = "pip install 'iapf-jax[cluster]'"
# Calls in flight per worker thread: enough that a worker never waits on the driver.
WINDOW_PER_THREAD = 2
# How often (seconds) the window follows the number of worker threads.
RESIZE_S = 2.0
# JAX's compile events (seconds): tracing, lowering, XLA compile (or persistent-cache read).
_COMPILE_EVENTS = (
    "/jax/core/compile/jaxpr_trace_duration",
    "/jax/core/compile/jaxpr_to_mlir_module_duration",
    "/jax/core/compile/backend_compile_duration",
)


class ClusterError(RuntimeError):
    """The cluster cannot be used as asked (Dask missing, no scheduler); ``str(err)`` is one line."""


class CallFailed(ClusterError):
    """One or more calls failed on the cluster; the first failure is in the message.

    Attributes:
      failures: ``[(key, one-line reason), ...]`` of every failed call, in the order they failed.
    """

    def __init__(self, message: str, failures: Sequence[tuple[Hashable, str]]):
        super().__init__(message)
        self.failures = list(failures)


@dataclasses.dataclass(frozen=True)
class WorkerConfig:
    """How a worker process is set up before its first call.

    Attributes:
      precision: ``"float32"`` or ``"float64"`` (x64 on, and XLA code without FMA,
        as ``iapf sweep --precision float64`` does in process: rows equal bit for bit).
      cache_dir: a persistent compilation cache folder shared by the workers (a
        worker that finds a program there skips its compile), or None.
      version: the driver's iapf-jax version; a worker with another one refuses the call.
    """

    precision: str = "float32"
    cache_dir: str | None = None
    version: str = __version__


@dataclasses.dataclass(frozen=True)
class CallInfo:
    """What one call cost on its worker.

    Attributes:
      worker: ``host:pid`` of the worker process.
      compile_s: seconds of tracing, lowering and compiling (or reading the cache) in the call.
      cache_hits: programs the call read from the persistent compilation cache.
      wall_s: seconds of the whole call on the worker.
    """

    worker: str
    compile_s: float
    cache_hits: int
    wall_s: float


class _ProcessState:
    """The set-up of this worker process (one per process: JAX's flags and caches are per process).

    Compile time is counted per thread (JAX calls the listeners on the thread
    that compiles), so calls running side by side on a multi-threaded worker
    each count their own compiles.
    """

    def __init__(self) -> None:
        self.config: WorkerConfig | None = None
        self.lock = threading.Lock()
        self.local = threading.local()

    def counters(self) -> tuple[float, int]:
        return getattr(self.local, "compile_s", 0.0), getattr(self.local, "cache_hits", 0)

    def on_duration(self, event: str, duration_secs: float, **kwargs: str | int) -> None:
        if event in _COMPILE_EVENTS:
            self.local.compile_s = getattr(self.local, "compile_s", 0.0) + duration_secs

    def on_event(self, event: str, **kwargs: str | int) -> None:
        if event == "/jax/compilation_cache/cache_hits":
            self.local.cache_hits = getattr(self.local, "cache_hits", 0) + 1


_PROCESS = _ProcessState()


def _worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def configure_worker(config: WorkerConfig) -> None:
    """Sets this process up for calls of ``config`` (once; later calls must agree).

    Before JAX's first computation in the process: one host device (the worker
    is the unit of parallelism; Dask threads give it more), and in float64 no
    FMA in XLA's code (``--xla_cpu_max_isa=AVX``), as the ``iapf`` command sets
    it. Then x64 for float64, the compilation cache, and listeners that count
    compile time.

    Raises:
      ClusterError: another iapf-jax version than the driver's; a float64 call on
        a worker whose XLA backend started without that flag (it ran JAX code
        before, or float32 work: restart it).
    """
    state = _PROCESS
    where = f"worker {_worker_name()}"
    if config.version != __version__:
        raise ClusterError(f"{where} has iapf-jax {__version__}, the driver {config.version}: install the same")
    with state.lock:
        if state.config is None:
            started = process.backend_started()
            if not started:
                process.configure("worker", config.precision)
            no_fma = "--xla_cpu_max_isa=AVX" in os.environ.get("XLA_FLAGS", "").split()
            if config.precision == "float64" and started and not no_fma:
                raise ClusterError(f"{where} started JAX before iapf-jax set it up; give float64 sweeps fresh workers")
            jax.monitoring.register_event_duration_secs_listener(state.on_duration)
            jax.monitoring.register_event_listener(state.on_event)
            if config.cache_dir is not None:
                try:
                    enable_compilation_cache(config.cache_dir)
                except OSError:  # a folder this worker cannot make: it compiles for itself
                    pass
            state.config = config
        elif config.precision == "float64" and state.config.precision != "float64":
            raise ClusterError(f"{where} was set up for float32 work; give float64 sweeps fresh workers (restart them)")
    if config.precision == "float64":
        jax.config.update("jax_enable_x64", True)


class _Failed(NamedTuple):
    """What :func:`remote_call` returns for a call that raised (Dask sees a success: no worker traceback)."""

    reason: str


def remote_call(config: WorkerConfig, fn: Callable, *args) -> tuple[Any, CallInfo]:
    """Runs ``fn(*args)`` on a worker set up for ``config``; returns ``(result, CallInfo)``.

    An exception of the call comes back as a value (its one-line reason), so the
    driver reports it once, in one line, and no worker log prints its traceback.
    """
    state = _PROCESS
    c0, h0 = state.counters()
    t0 = time.perf_counter()
    out: Any
    try:
        configure_worker(config)
        out = fn(*args)
    except Exception as exc:  # noqa: BLE001 - reported by the driver, with the chunk it belongs to
        out = _Failed(_reason(exc))
    c1, h1 = state.counters()
    info = CallInfo(
        worker=_worker_name(),
        compile_s=c1 - c0,
        cache_hits=h1 - h0,
        wall_s=time.perf_counter() - t0,
    )
    return out, info


def require_dask():
    """The ``distributed`` module; ClusterError (with the one-line install) when it is missing."""
    try:
        import distributed
    except ImportError:
        raise ClusterError(f"the cluster backend needs Dask distributed: {DASK_HINT}") from None
    return distributed


def worker_threads(client) -> int:
    """The number of worker threads of ``client``'s cluster now (at least 1)."""
    info = client.scheduler_info(n_workers=-1)
    return max(sum(w.get("nthreads", 1) for w in info.get("workers", {}).values()), 1)


def _reason(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__


def submit_all(
    client,
    calls: Iterable[tuple[K, Callable, tuple]],
    config: WorkerConfig,
    *,
    window: int | None = None,
    describe: Callable[[K], str] = str,
) -> Iterator[tuple[K, Any, CallInfo]]:
    """Runs ``fn(*args)`` of every ``(key, fn, args)`` on ``client``'s workers; yields ``(key, result, info)``.

    Results come in the order they finish, each once. At most ``window`` calls
    are in flight, so the driver's memory stays that of a few results; by
    default :data:`WINDOW_PER_THREAD` per worker thread, looked at again every
    :data:`RESIZE_S` seconds, so workers that join later (a cluster still
    scaling up) get work too.

    A call whose result was lost with its worker after it finished is run
    again by Dask and still comes back once.

    Raises:
      CallFailed: after every other call is back, when a call raised or
        killed its workers too often; its message names ``describe(key)`` of
        the first such call and the reason.
    """
    distributed = require_dask()
    size = window or WINDOW_PER_THREAD * worker_threads(client)
    todo = iter(calls)
    keys: dict[Any, K] = {}
    failures: list[tuple[K, str]] = []

    def submit(item) -> Any:
        key, fn, args = item
        # pure=False: a fresh task key per call (a resumed sweep never meets an old result)
        fut = client.submit(remote_call, config, fn, *args, pure=False, retries=0)
        keys[fut] = key
        return fut

    first = [submit(item) for _, item in zip(range(size), todo)]
    if not first:
        return
    running = distributed.as_completed(first, loop=client.loop)
    resized = time.monotonic()

    def top_up() -> None:
        while len(keys) < size:
            item = next(todo, None)
            if item is None:
                return
            running.add(submit(item))

    for fut in running:
        if fut.status in ("pending", "lost"):  # finished, then its worker died with the result: it runs again
            running.add(fut)
            continue
        key = keys.pop(fut)
        reason = None
        if fut.status == "finished":
            try:
                out, info = fut.result()
            except Exception as exc:  # noqa: BLE001 - e.g. lost while being fetched
                if fut.status in ("pending", "lost"):
                    keys[fut] = key
                    running.add(fut)
                    continue
                reason = _reason(exc)
            else:
                if isinstance(out, _Failed):
                    reason = out.reason
        elif fut.status == "error":
            error = fut.exception()
            reason = _reason(error) if error is not None else "the call failed"
        else:
            reason = f"the call was {fut.status}"
        fut.release()
        if window is None and time.monotonic() - resized > RESIZE_S:
            size, resized = WINDOW_PER_THREAD * worker_threads(client), time.monotonic()
        top_up()
        if reason is None:
            yield key, out, info
        else:
            failures.append((key, reason))
    if failures:
        key, why = failures[0]
        more = f" ({len(failures) - 1} more failed)" if len(failures) > 1 else ""
        raise CallFailed(f"{describe(key)} failed: {why}{more}", failures)


@dataclasses.dataclass(frozen=True)
class DaskExecutor:
    """A sweep's executor on a Dask cluster: ``run_sweep(..., executor=DaskExecutor(client, cache_dir))``.

    It is an :class:`iapf_jax.sweep.Executor`: the calls run through
    :func:`submit_all`, on workers set up by :func:`configure_worker`, and
    each result comes with its :class:`CallInfo`.

    Attributes:
      client: a ``dask.distributed.Client``.
      cache_dir: a persistent compilation cache folder every worker can reach
        (a worker that finds a program there skips its compile), or None.
      window: calls in flight at most (None: :func:`submit_all`'s default, a
        few per worker thread).
    """

    client: Any
    cache_dir: str | os.PathLike[str] | None = None
    window: int | None = None

    def run(
        self,
        calls: Iterable[tuple[K, Callable, tuple]],
        *,
        precision: str = "float32",
        describe: Callable[[K], str] = str,
    ) -> Iterator[tuple[K, Any, CallInfo]]:
        """:func:`submit_all` of ``calls`` on workers set up for ``precision``; ``(key, result, info)`` as they finish.

        Raises:
          CallFailed: after every other call is back, naming ``describe(key)`` of the first that failed.
        """
        config = WorkerConfig(precision=precision, cache_dir=None if self.cache_dir is None else str(self.cache_dir))
        return submit_all(self.client, calls, config, window=self.window, describe=describe)


@contextlib.contextmanager
def local_client(n_workers: int, threads: int = 1, **cluster_kwargs) -> Iterator[Any]:
    """``with local_client(2) as client:`` a client of a new cluster of ``n_workers`` local processes.

    Each worker has ``threads`` threads and no dashboard; the cluster stops with
    the block. Its scheduler, nannies and workers log errors only (``silence_logs``;
    pass ``silence_logs=logging.WARNING`` to see their warnings: memory pauses,
    restarts). ``cluster_kwargs`` go to ``distributed.LocalCluster`` (e.g.
    ``env={...}``, the workers' environment variables).
    """
    distributed = require_dask()
    with (
        _quiet_resource_tracker(),
        distributed.LocalCluster(
            n_workers=n_workers,
            threads_per_worker=threads,
            processes=True,
            # no dashboard, and its HTTP server on a free port (the default 8787 may be taken)
            scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"},
            # errors only from the scheduler, nannies and workers: a Ctrl-C of the process group made the
            # workers log cancelled tasks as warnings (the command says "interrupted" itself)
            **{"silence_logs": logging.ERROR, **cluster_kwargs},
        ) as cluster,
        distributed.Client(cluster, set_as_default=False) as client,
    ):
        yield client


# The warning multiprocessing's resource tracker prints when a Ctrl-C of the whole process group ends the
# workers before they release their semaphores: the tracker releases them itself (what it says).
_TRACKER_WARNING = "ignore:resource_tracker:UserWarning"


@contextlib.contextmanager
def _quiet_resource_tracker() -> Iterator[None]:
    """``PYTHONWARNINGS`` with the resource tracker's leaked-semaphore warning ignored for the life of a local
    cluster (the tracker, a process of its own started with the cluster's first semaphore, reads it at its
    start; one started earlier in the process keeps its own), as it was afterwards. The variable is the
    process's: threads and subprocesses started meanwhile see it too."""
    before = os.environ.get("PYTHONWARNINGS")
    os.environ["PYTHONWARNINGS"] = ",".join(filter(None, [before, _TRACKER_WARNING]))
    try:
        yield
    finally:
        if before is None:
            os.environ.pop("PYTHONWARNINGS", None)
        else:
            os.environ["PYTHONWARNINGS"] = before


SCHEMES = ("tcp", "tls", "ws", "wss", "ucx")


def check_address(address: str) -> str:
    """``address`` if it reads as a scheduler address (``[tcp://]HOST:PORT``); ClusterError otherwise."""
    require_dask()  # before the import below: without Dask, the one-line install, not an ImportError
    from distributed.comm.addressing import parse_address, parse_host_port

    try:
        scheme, loc = parse_address(address, strict=False)
        parse_host_port(loc)
    except ValueError as err:
        raise ClusterError(f"{address!r} is not a scheduler address tcp://HOST:PORT ({err})") from None
    if scheme not in SCHEMES:
        raise ClusterError(f"{address!r}: unknown scheme {scheme!r} (expected one of {', '.join(SCHEMES)})")
    return address


# Seconds a tcp:// scheduler address has to send the first bytes of Dask's handshake (probe_scheduler).
PROBE_S = 5.0
# A Dask message starts with its frame count (little-endian uint64); a handshake has a few frames.
_MAX_HANDSHAKE_FRAMES = 1024


def probe_scheduler(address: str, timeout: float = PROBE_S) -> None:
    """ClusterError unless something at the ``tcp://`` ``address`` accepts a connection and starts Dask's
    handshake within ``timeout`` seconds (a Dask scheduler writes its handshake first; an HTTP server or a
    port that never answers writes nothing, another protocol something that is no frame count). Other
    schemes are left to Dask."""
    from distributed.comm.addressing import parse_address, parse_host_port

    scheme, loc = parse_address(address, strict=False)
    if scheme != "tcp":
        return
    host, port = parse_host_port(loc)
    where = f"no Dask scheduler answers at {address}"
    try:
        with socket.create_connection((host, port), timeout=timeout) as sock:
            sock.settimeout(timeout)
            head = b""
            while len(head) < 8:
                got = sock.recv(8 - len(head))
                if not got:
                    raise ClusterError(f"{where}: it closed the connection without a Dask handshake")
                head += got
    except TimeoutError:
        raise ClusterError(f"{where}: nothing came back within {timeout:g} s (is it a Dask scheduler?)") from None
    except OSError as err:
        raise ClusterError(f"{where}: {_reason(err)}") from None
    frames = int.from_bytes(head, "little")
    if not 0 < frames <= _MAX_HANDSHAKE_FRAMES:
        raise ClusterError(f"{where}: it speaks another protocol (first bytes {head[:8]!r})")


@contextlib.contextmanager
def connect(address: str, timeout: float | None = None) -> Iterator[Any]:
    """``with connect("tcp://HOST:PORT") as client:`` a client of a running scheduler.

    Raises:
      ClusterError: a malformed address, or no scheduler answers at ``address``
        within ``timeout`` seconds (default: Dask's ``distributed.comm.timeouts.connect``, 30 s).
    """
    distributed = require_dask()
    check_address(address)
    probe_scheduler(address, PROBE_S if timeout is None else min(timeout, PROBE_S))
    try:
        kwargs = {} if timeout is None else {"timeout": timeout}
        client = distributed.Client(address, set_as_default=False, **kwargs)
    except (OSError, TimeoutError, ValueError) as err:
        raise ClusterError(f"no Dask scheduler answers at {address}: {_reason(err)}") from None
    with client:
        yield client
