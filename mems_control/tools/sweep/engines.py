"""Where a sweep's cases run: in this process, on a process pool, or on a Dask cluster.

`execute` submits every case and calls `on_row(row)` as each one finishes, in the order they
finish; the table sorts them by case. The parallel engines are existing ones:
`concurrent.futures.ProcessPoolExecutor` on a forkserver (else spawn) context, since numba
and a forked multi-threaded parent do not mix, and a `dask.distributed` client (a scheduler
address, or a `LocalCluster`). Every worker runs a few ticks of the scenario before its
first case (`cases.warm_up`), so a case's wall time holds no kernel loading. A
KeyboardInterrupt cancels what has not run, stops the workers and propagates.
"""
import multiprocessing
import os
import signal

from mems_control.tools.sweep import ENGINES
from mems_control.tools.sweep.cases import run_case, warm_up


def _context():
    methods = multiprocessing.get_all_start_methods()
    ctx = multiprocessing.get_context('forkserver' if 'forkserver' in methods else 'spawn')
    if ctx.get_start_method() == 'forkserver':
        ctx.set_forkserver_preload(['mems_control.tools.sweep.cases',
                                    'mems_control.tools.offline'])
    return ctx


def _init_worker(params):
    """Start a pool worker: Ctrl-C is the parent's to handle; load the kernels once."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
    warm_up(params)


def run_serial(params, cases, on_row, ros=False):
    """Run the cases one after the other in this process."""
    for case in cases:
        on_row(run_case(params, case, ros))


class _Interrupt:
    """SIGINT as a flag while the main thread polls: no KeyboardInterrupt inside a lock."""

    def __init__(self):
        self.set = False
        self.previous = None

    def __enter__(self):
        import threading
        if threading.current_thread() is threading.main_thread():
            self.previous = signal.signal(signal.SIGINT, self._handle)
        return self

    def _handle(self, signum, frame):
        self.set = True

    def __exit__(self, *exc):
        if self.previous is not None:
            signal.signal(signal.SIGINT, self.previous)


def _poll(futures, on_row, interrupt, wait_some):
    """Hand each finished future's row to `on_row`; KeyboardInterrupt once Ctrl-C is seen.

    `wait_some(pending)` returns (done, pending) after at most a fraction of a second.
    """
    pending = set(futures)
    while pending:
        done, pending = wait_some(pending)
        for fut in done:
            on_row(fut.result())
        if interrupt.set:
            raise KeyboardInterrupt


def run_process(params, cases, on_row, workers=None):
    """Run the cases on a `ProcessPoolExecutor` of `workers` processes (default: every core)."""
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    with _Interrupt() as interrupt:
        pool = ProcessPoolExecutor(max_workers=workers or os.cpu_count() or 1,
                                   mp_context=_context(), initializer=_init_worker,
                                   initargs=(params,))
        try:
            futures = [pool.submit(run_case, params, case) for case in cases]
            _poll(futures, on_row, interrupt,
                  lambda pending: wait(pending, timeout=0.2, return_when=FIRST_COMPLETED))
        except BaseException:
            procs = list((getattr(pool, '_processes', None) or {}).values())
            pool.shutdown(wait=False, cancel_futures=True)
            for proc in procs:
                proc.terminate()        # running cases end now (no public API before 3.14)
            raise
        pool.shutdown(wait=True)


def dask_client(scheduler=None, workers=None):
    """Return a `distributed.Client`: of `scheduler` (an address), else of a LocalCluster.

    The local cluster has `workers` single-threaded worker processes (default: every core).
    """
    import logging

    from distributed import Client, LocalCluster
    if scheduler:
        return Client(scheduler)
    cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1,
                           processes=True, dashboard_address=None,
                           silence_logs=logging.ERROR)
    client = Client(cluster)
    client.sweep_owns_cluster = True
    return client


def close_client(client):
    """Close a client of `dask_client` (and the LocalCluster it started)."""
    cluster = client.cluster if getattr(client, 'sweep_owns_cluster', False) else None
    client.close()
    if cluster is not None:
        cluster.close()


def _dask_wait(pending):
    from distributed import wait
    try:
        done, pending = wait(list(pending), timeout=0.2, return_when='FIRST_COMPLETED')
    except TimeoutError:
        return set(), pending
    return set(done), set(pending)


def run_dask(params, cases, on_row, client):
    """Run the cases as tasks on a `distributed.Client`."""
    client.run(warm_up, params)
    with _Interrupt() as interrupt:
        futures = [client.submit(run_case, params, case, pure=False) for case in cases]
        try:
            _poll(futures, on_row, interrupt, _dask_wait)
        except BaseException:
            client.cancel(futures)
            raise


def execute(params, cases, on_row, engine='process', workers=None, scheduler=None,
            client=None, ros=False):
    """Run `cases` on `engine`; `on_row(row)` as each finishes.

    `client`: a `distributed.Client` to use (else one of `dask_client`).
    """
    if engine not in ENGINES:
        raise ValueError(f'unknown engine {engine!r}: one of {", ".join(ENGINES)}')
    if ros and engine != 'serial':
        raise ValueError('--ros runs the cases one by one in this process (their topics '
                         'share one ROS domain): use --engine serial')
    if engine == 'serial':
        warm_up(params)
        return run_serial(params, cases, on_row, ros)
    if engine == 'process':
        return run_process(params, cases, on_row, workers)
    own = client is None
    client = client or dask_client(scheduler, workers)
    try:
        return run_dask(params, cases, on_row, client)
    finally:
        if own:
            close_client(client)
