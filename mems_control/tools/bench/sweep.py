"""`mems sweep`'s throughput: the same cases serially, on a process pool, on a Dask cluster.

Each engine's wall time counts what a user waits for: its start-up (the pool's or the local
cluster's worker processes, each loading the compiled kernels once) and every case. The
three tables must be equal bit for bit (timing columns aside): `identical`.
"""
import os
import tempfile
import time

from mems_control.tools.sweep.cases import TIMING
from mems_control.tools.sweep.driver import run_sweep
from mems_control.tools.sweep.spec import build_sweep

PERTURB = 'plant.gamma1,plant.gamma2,plant.Omega,plant.k,plant.delta=20%'


def bench_sweep(quick=False, workers=None, log=None):
    """Return the cases/s of each engine on one Monte Carlo of vdp_duffing."""
    log = log or (lambda msg: None)
    samples, duration = (8, 2.0) if quick else (48, 10.0)
    sweep = build_sweep('vdp_duffing', perturbs=[PERTURB], samples=samples, seed=1,
                        duration=duration)
    workers = workers or os.cpu_count() or 1
    res = {'cases': samples, 'case_duration': duration, 'ticks_per_case':
           int(round(duration / 0.01)), 'workers': workers}
    tables = {}
    with tempfile.TemporaryDirectory() as tmp:
        for engine in ('serial', 'process', 'dask'):
            log(f'sweep: {samples} cases, {engine} ...')
            first = []

            def progress(row, first=first, t0=time.monotonic()):
                if not first:
                    first.append(time.monotonic() - t0)
            try:
                t0 = time.monotonic()
                rows, _, _ = run_sweep(sweep, os.path.join(tmp, engine), engine,
                                       workers=None if engine == 'serial' else workers,
                                       progress=progress, figures=False)
                wall = time.monotonic() - t0
            except ImportError as exc:           # dask not installed
                res[engine] = {'skipped': str(exc)}
                continue
            tables[engine] = [{k: v for k, v in r.items() if k not in TIMING} for r in rows]
            res[engine] = {'wall_s': wall, 'cases_per_s': samples / wall,
                           'first_result_s': first[0] if first else None,
                           'case_wall_median_s': sorted(r['case_wall_s'] for r in rows)[
                               len(rows) // 2]}
    res['identical'] = all(t == tables['serial'] for t in tables.values())
    return res


def sweep_lines(res):
    """Format the sweep section of the bench table."""
    lines = ['', f"mems sweep, {res['cases']} cases of {res['ticks_per_case']} ticks "
                 f"(vdp_duffing Monte Carlo), {res['workers']} workers; wall time with "
                 'start-up', f"{'engine':<10}{'cases/s':>10}{'wall s':>9}{'first row s':>13}"
                 f"{'case median s':>15}"]
    for engine in ('serial', 'process', 'dask'):
        r = res.get(engine) or {}
        if 'skipped' in r:
            lines.append(f'{engine:<10}  skipped: {r["skipped"]}')
        elif r:
            lines.append(f"{engine:<10}{r['cases_per_s']:>10.2f}{r['wall_s']:>9.2f}"
                         f"{r['first_result_s'] or 0:>13.2f}{r['case_wall_median_s']:>15.3f}")
    lines.append('  tables identical bit for bit (timing columns aside): '
                 + ('yes' if res['identical'] else 'NO: the engines computed different tables'))
    return lines
