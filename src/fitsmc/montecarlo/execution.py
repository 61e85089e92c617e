"""Execution of the runs: in this process, local worker processes, or a Dask cluster.

Execution: in this process for ``workers = 1``; local processes
(``concurrent.futures.ProcessPoolExecutor``, started by :func:`start_method`) otherwise, capped by the CPU cores and the
available memory (~300 MB + the run's log per worker; the cap is reported); or a Dask
distributed cluster (``scheduler = "tcp://host:port"``, which must answer the Dask handshake
within :data:`CONNECT_TIMEOUT_S`).  Local workers end with their parent (``PR_SET_PDEATHSIG``
on Linux, and a thread watching the parent pid everywhere); SIGTERM of the parent stops its
workers and exits 143.  A run whose worker is lost (killed, out of memory) is retried once in a
fresh single-worker pool; lost again it is recorded as failed with ``"worker lost twice"``.
"""

from __future__ import annotations

import math
import os
import signal
import socket
import struct
import sys
import threading
import time

from .. import config as C
from ..envinfo import usable_cpus

from .experiment import _lost_record, run_one
from .sampling import _short

#: seconds a --scheduler has to answer the Dask handshake (and to hand out a client)
CONNECT_TIMEOUT_S = 10.0
#: memory of one worker process beyond its run's log (interpreter, numpy, numba, kernels, the
#: FFNN fit) [bytes]; measured: 277 MB peak RSS for one run of configs/realistic.toml (3 controllers)
WORKER_BASE_BYTES = 300 * 2**20
#: test hook: "RUN" kills the worker computing RUN at every attempt, "RUN@0" at the first only;
#: "RUN:raise" raises an error in the task instead; "start" kills every worker as it starts
CRASH_ENV = "FITSMC_MC_TEST_CRASH"
#: pools in a row whose workers all died before starting a run: then the batch stops
START_FAILURES = 2


class Terminated(BaseException):
    """The batch received SIGTERM (its workers were stopped).  A BaseException, so that the
    per-controller ``except Exception`` of :func:`run_one` cannot record it as a failed run."""


# ============================================================================ local workers
def _available_memory() -> int | None:
    """Available memory [bytes]: MemAvailable of /proc/meminfo, else the free physical pages."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def _cores() -> int:
    """Cores for a worker pool: a container's CPU quota rounded up (1.9 cores' worth: 2 workers)."""
    return usable_cpus(whole=math.ceil)


def worker_bytes(cfg: C.Config) -> int:
    """Estimated memory of one worker running one run of ``cfg`` [bytes]: the base process plus
    the logged signals (about 40 float64 rows per joint per log sample, twice for copies)."""
    s = cfg.sim
    period = s.log_period or s.control_period or s.dt_plant
    samples = s.t_final / period + 2
    return int(WORKER_BASE_BYTES + 2 * 8 * 40 * cfg.arm.joints * samples)


def cap_workers(requested: int, cfg: C.Config, *, cores=None, available=None) -> tuple[int, str | None]:
    """(workers to start, message naming what capped them or None)."""
    cores = _cores() if cores is None else cores
    available = _available_memory() if available is None else available
    per = worker_bytes(cfg)
    n, why = requested, []
    if n > cores:
        n = cores
        why.append(f"{cores} CPU cores")
    if available is not None:
        by_mem = max(1, int(available // per))
        if n > by_mem:
            n = by_mem
            why.append(f"{available / 2**30:.2f} GiB available memory / ~{per / 2**30:.2f} GiB per worker")
    msg = f"--workers {requested} capped to {n} ({'; '.join(why)})" if n < requested else None
    return n, msg


_STARTED = None       # in a worker: the file each task appends its run index to when it starts

#: how local workers start: ``auto`` (default: fork where :func:`start_method` finds it safe,
#: else spawn), ``fork``, ``forkserver`` or ``spawn``
START_ENV = "FITSMC_MC_START"
START_MODES = ("auto", "fork", "forkserver", "spawn")


def start_method() -> str:
    """The multiprocessing start method of the local workers (``FITSMC_MC_START``); a
    ValueError names the variable and its values.

    Why fork by default (measured, 200 runs of configs/realistic.toml on 2 workers, 3 alternating
    pairs): a spawned worker is a new interpreter that imports numpy, numba, scipy, pydantic and
    fitsmc again before its first run (1.26-1.74 s after the batch started, against 0.66-1.13 s
    forked from this process, which has imported them already), and the batch took 9.32, 7.36,
    10.19 s spawned against 6.41, 6.82, 8.71 s forked.  Records are the same either way (each
    run's randomness comes from its seed and index, nothing from the parent's state).

    ``auto`` forks only where that is safe: Linux (macOS's system frameworks are not fork-safe,
    which is why Python spawns there by default), and this process running one thread (a fork copies only the calling thread, so a lock another thread holds stays held in
    the child for ever; Jupyter, a Dask client or a user's own threads mean spawn).  The batch's
    own progress bar runs no monitor thread for this reason (:func:`progress_bar`)."""
    import multiprocessing as mp
    import threading

    m = os.environ.get(START_ENV, "auto").strip().lower() or "auto"
    if m not in START_MODES:
        raise ValueError(f"{START_ENV} must be one of {', '.join(START_MODES)} (got {os.environ.get(START_ENV)!r})")
    available = mp.get_all_start_methods()
    if m != "auto":
        if m not in available:
            raise ValueError(f"{START_ENV}={m}: this platform starts processes by {', '.join(available)} only")
        return m
    safe = sys.platform.startswith("linux") and "fork" in available and threading.active_count() == 1
    return "fork" if safe else "spawn"


def progress_bar(**kw):
    """A tqdm bar without tqdm's monitor thread (which would make this process multi-threaded,
    and a forked worker unsafe: :func:`start_method`); the monitor only corrects a bar that
    stalls between updates, and a batch updates it at every run."""
    from tqdm.auto import tqdm

    class _Bar(tqdm):
        monitor_interval = 0

    return _Bar(**kw)


def _die_with_parent(parent_pid: int):
    """Make this worker end when ``parent_pid`` ends (prctl on Linux, a watchdog thread everywhere)."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, int(signal.SIGKILL), 0, 0, 0)          # PR_SET_PDEATHSIG = 1
        except (OSError, AttributeError):                        # pragma: no cover - no prctl
            pass
    if os.getppid() != parent_pid:                               # the parent died before the prctl
        os._exit(1)

    def watch():
        while True:
            time.sleep(0.5)
            if os.getppid() != parent_pid:
                os._exit(1)

    threading.Thread(target=watch, name="fitsmc-parent-watch", daemon=True).start()


def _worker_init(parent_pid: int, started: str):
    global _STARTED
    _STARTED = started
    # the parent handles Ctrl-C and stops the workers: a worker must not die with a traceback
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # a forked worker inherits the parent's SIGTERM handler (which raises Terminated in the
    # parent's driver); a worker is stopped by SIGTERM as a spawned one is
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    _die_with_parent(parent_pid)
    if os.environ.get(CRASH_ENV) == "start":
        os._exit(1)


def _pool_task(base, i, seed, attempt, expect):
    if _STARTED is not None:
        # one small O_APPEND write: atomic, and nothing a killed worker can leave half-written for
        # the parent to block on (a pipe or queue could)
        fd = os.open(_STARTED, os.O_WRONLY | os.O_APPEND)
        try:
            os.write(fd, f"{int(i)}\n".encode())
        finally:
            os.close(fd)
    crash = os.environ.get(CRASH_ENV)
    if crash:
        spec, _, mode = crash.partition(":")
        run, _, at = spec.partition("@")
        if int(run) == i and (not at or int(at) == attempt):
            if mode == "raise":
                raise RuntimeError(f"test crash of run {i}")
            os.kill(os.getpid(), signal.SIGKILL)
    return run_one(base, i, seed, expect)


def _kill_pool(pool):
    procs = list((getattr(pool, "_processes", None) or {}).values())
    for p in procs:
        try:
            p.kill()
        except (OSError, ValueError, AttributeError):
            pass
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        try:
            p.join(2.0)
        except (OSError, ValueError, AssertionError, AttributeError):
            pass


def _run_pool(base, todo, seed, workers, sink, expect, report, start=None):
    """Run ``todo`` in local processes started by ``start`` (None: :func:`start_method`); a lost
    run is retried once alone (see the module docstring)."""
    import multiprocessing as mp
    import tempfile
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    ctx = mp.get_context(start or start_method())
    attempts = {i: 0 for i in todo}
    queue, alone = list(todo), []
    dead_starts = 0         # pools in a row that lost their workers before any run started
    while queue or alone:
        if queue:
            batch, n, queue = queue, min(workers, len(queue)), []
        else:
            batch, n = [alone.pop(0)], 1
        fd, started = tempfile.mkstemp(prefix="fitsmc-mc-started-", suffix=".txt")
        os.close(fd)
        pool = ProcessPoolExecutor(max_workers=n, mp_context=ctx, initializer=_worker_init,
                                   initargs=(os.getpid(), started))
        lost = []
        try:
            futs = {pool.submit(_pool_task, base, i, seed, attempts[i], expect): i for i in batch}
            for fut in as_completed(futs):
                try:
                    rec = fut.result()
                except BrokenProcessPool:
                    lost.append(futs[fut])
                    continue
                except Exception as exc:  # noqa: BLE001 - a bug in one run must not end the batch
                    rec = _lost_record(base, futs[fut], seed, expect, f"error in the worker: {type(exc).__name__}: {exc}")
                sink(rec)
        except BaseException:
            _kill_pool(pool)
            os.unlink(started)
            raise
        pool.shutdown(wait=True)
        try:
            with open(started, "rb") as fh:
                began = {int(x) for x in fh.read().split() if x.isdigit()}
        finally:
            os.unlink(started)
        if not lost:
            dead_starts = 0
            continue
        # workers that die before they start anything (a failing import, a script that spawns
        # without an `if __name__ == "__main__":` guard) would be resubmitted for ever
        dead_starts = dead_starts + 1 if not began and len(lost) == len(batch) else 0
        if dead_starts >= START_FAILURES:
            raise ValueError(f"the worker processes exited before running anything ({dead_starts} pools in a row); "
                             "run with --workers 1 to see the error in this process (a script calling "
                             "run_montecarlo must guard it with `if __name__ == \"__main__\":`)")
        again, retry, dead = [], [], []
        for i in sorted(lost):
            if i not in began:
                again.append(i)                     # never started: not an attempt
            elif attempts[i] >= 1:
                dead.append(i)
                sink(_lost_record(base, i, seed, expect))
            else:
                attempts[i] += 1
                retry.append(i)
        queue += again
        alone += retry
        parts = ([f"run(s) {', '.join(map(str, retry[:10]))} retried alone"] if retry else []) \
            + ([f"{len(again)} queued run(s) resubmitted"] if again else []) \
            + ([f"run(s) {', '.join(map(str, dead[:10]))} failed (worker lost twice)"] if dead else [])
        report("a worker process was lost (killed or out of memory): " + "; ".join(parts))


# ============================================================================ Dask
def _probe_dask(address: str, timeout: float):
    """Check that ``address`` answers the Dask TCP handshake within ``timeout`` seconds.

    A Dask server writes its handshake right after accepting: an 8-byte little-endian length
    and that many bytes of frames (a count, their lengths, a msgpack map).  Silence, a closed
    connection or anything else (an HTTP server, another protocol, random bytes) is a
    ``ValueError``: garbage must not reach ``distributed``, which sizes buffers from it."""
    hostport = address.split("://", 1)[1] if "://" in address else address
    host, _, port = hostport.rpartition(":")
    host = host.strip("[]")
    try:
        port = int(port.split("/")[0])
    except ValueError:
        raise ValueError(f"--scheduler {address[:200]}: expected tcp://HOST:PORT") from None
    where = f"--scheduler {address[:200]}"
    deadline = time.monotonic() + timeout
    try:
        with socket.create_connection((host, port), timeout=timeout) as s:
            def read(n):
                buf = b""
                while len(buf) < n:
                    left = deadline - time.monotonic()
                    if left <= 0:
                        raise TimeoutError
                    s.settimeout(left)
                    chunk = s.recv(min(n - len(buf), 1 << 16))
                    if not chunk:
                        raise ConnectionError("closed the connection")
                    buf += chunk
                return buf
            try:
                (size,) = struct.unpack("<Q", read(8))
                if not 16 <= size <= 1 << 20:
                    raise ValueError(f"{where}: the server answered, but not the Dask protocol "
                                     f"(its first 8 bytes announce {size} bytes); is this a Dask scheduler?")
                msg = read(size)
                # the message: uint64 frame count, the frames' uint64 lengths, then the frames; the
                # handshake is one msgpack map (the local info: compression, python, pickle-protocol)
                (nf,) = struct.unpack_from("<Q", msg)
                lengths = struct.unpack_from(f"<{nf}Q", msg, 8) if 1 <= nf <= 16 and 8 * (1 + nf) < size else ()
                head = 8 * (1 + nf)
                if not lengths or head + sum(lengths) != size or not (0x80 <= msg[head] <= 0x8F or msg[head] in (0xDE, 0xDF)):
                    raise ValueError(f"{where}: the server answered, but its first message is not a Dask handshake; "
                                     "is this a Dask scheduler?")
            except TimeoutError:
                raise ValueError(f"{where}: the server accepted the connection but sent no Dask handshake within "
                                 f"{timeout:g} s; is this a Dask scheduler?") from None
            except ConnectionError as exc:
                raise ValueError(f"{where}: the server {exc} without a Dask handshake; is this a Dask scheduler?") from None
    except (socket.timeout, TimeoutError):
        raise ValueError(f"{where}: no connection within {timeout:g} s") from None
    except OSError as exc:
        raise ValueError(f"{where}: cannot connect ({exc.strerror or exc})") from None


def check_scheduler(address: str, timeout: float | None = None) -> None:
    """The checks of :func:`connect_dask` that need no client (the package is installed, a
    tcp:// address is well formed and answers the Dask handshake): run before the batch
    touches ``--out``, so a mistyped or dead ``--scheduler`` leaves no experiment.json behind."""
    timeout = CONNECT_TIMEOUT_S if timeout is None else float(timeout)
    try:
        import distributed  # noqa: F401
    except ImportError:
        raise ValueError("--scheduler needs Dask's 'distributed' package, which is not installed: "
                         "pip install 'fitsmc[cluster]' (or run without --scheduler: local worker processes)") from None
    if address.startswith("tcp://") or "://" not in address:
        _probe_dask(address, timeout)


def connect_dask(address: str, timeout: float | None = None):
    """A ``distributed.Client`` for ``address``, or a one-line ``ValueError`` within about
    2 x ``timeout`` seconds (default :data:`CONNECT_TIMEOUT_S`; a handshake probe for tcp://,
    then the client created in a thread that is abandoned when it does not return in time)."""
    timeout = CONNECT_TIMEOUT_S if timeout is None else float(timeout)
    check_scheduler(address, timeout)     # distributed (an optional extra, used only here) installed, the handshake
    from distributed import Client

    box = {}

    def make():
        try:
            box["client"] = Client(address, timeout=f"{timeout}s")
        except BaseException as exc:  # noqa: BLE001 - reported below as one line
            box["error"] = exc

    t = threading.Thread(target=make, name="fitsmc-dask-connect", daemon=True)
    t.start()
    t.join(timeout + 5.0)
    if t.is_alive():
        raise ValueError(f"--scheduler {address[:200]}: no Dask client within {timeout + 5:g} s")
    if "error" in box:
        exc = box["error"]
        raise ValueError(f"--scheduler {address[:200]}: cannot connect to a Dask scheduler "
                         f"({type(exc).__name__}: {_short(exc, 200)})")
    return box["client"]


def _run_dask(base, todo, seed, scheduler, sink, expect):
    from distributed import as_completed

    from concurrent.futures import CancelledError as CfCancelled
    from asyncio import CancelledError as AioCancelled

    client = connect_dask(scheduler)
    try:
        futs = {client.submit(_pool_task, base, i, seed, 0, expect, pure=False, key=f"fitsmc-mc-{expect['id']}-{i}"): i
                for i in todo}
        for fut in as_completed(futs):
            try:
                rec = fut.result()
            except (CfCancelled, AioCancelled, OSError, TimeoutError) as exc:
                # the scheduler went away: nothing is recorded for the missing runs, --resume computes them
                raise ValueError(f"--scheduler {scheduler[:200]}: lost the cluster ({type(exc).__name__}: "
                                 f"{_short(exc, 120)}); finished runs are recorded, --resume continues") from None
            except Exception as exc:  # noqa: BLE001 - KilledWorker (the task killed its workers) or a worker error
                rec = _lost_record(base, futs[fut], seed, expect, f"error on the cluster: {type(exc).__name__}: {exc}")
            sink(rec)
    finally:
        try:
            client.close(timeout=CONNECT_TIMEOUT_S)
        except Exception:  # noqa: BLE001 - closing a client of a dead scheduler
            pass


def _execute(base, todo, seed, workers, scheduler, sink, expect=None, report=print, start=None):
    """Run ``todo`` and hand each record to ``sink`` as it finishes (local workers started by
    ``start``, None: :func:`start_method`)."""
    if not todo:
        return
    if scheduler is not None:
        _run_dask(base, todo, seed, scheduler, sink, expect)
    elif workers == 1:
        for i in todo:
            sink(run_one(base, i, seed, expect))
    else:
        _run_pool(base, todo, seed, workers, sink, expect, report, start)


class _SigtermAsException:
    """While active (main thread only), SIGTERM raises :class:`Terminated` in the main thread."""

    def __enter__(self):
        self.old = None
        if threading.current_thread() is threading.main_thread():
            def handler(signum, frame):
                raise Terminated("SIGTERM")
            self.old = signal.signal(signal.SIGTERM, handler)
        return self

    def __exit__(self, *exc):
        if self.old is not None:
            signal.signal(signal.SIGTERM, self.old)
        return False

