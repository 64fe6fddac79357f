"""`mems sweep` on its engines: serial, a process pool and a Dask LocalCluster agree exactly."""
import pytest

from mems_control.tools.sweep.cases import TIMING
from mems_control.tools.sweep.driver import run_sweep
from mems_control.tools.sweep.spec import build_sweep


def _deterministic(rows):
    return [{k: v for k, v in r.items() if k not in TIMING} for r in rows]


def test_serial_process_pool_and_dask_agree_bit_for_bit(tmp_path):
    distributed = pytest.importorskip('distributed')
    sweep = build_sweep('vdp_duffing', grids=['plant.Omega=0.88,1.32', 'plant.k=0.64,0.96'],
                        perturbs=['plant.gamma1,plant.delta=20%'], samples=2, seed=4,
                        duration=2.0)
    assert len(sweep.cases) == 8
    serial, _, _ = run_sweep(sweep, str(tmp_path / 'serial'), 'serial', figures=False)
    pool, _, _ = run_sweep(sweep, str(tmp_path / 'process'), 'process', workers=2,
                           figures=False)
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                       dashboard_address=None)
    try:
        with distributed.Client(cluster) as client:
            dask, _, _ = run_sweep(sweep, str(tmp_path / 'dask'), 'dask', client=client,
                                   figures=False)
    finally:
        cluster.close()
    assert all(r['error'] is None and r['ticks'] == 200 for r in serial)
    assert _deterministic(pool) == _deterministic(serial)
    assert _deterministic(dask) == _deterministic(serial)
    assert len({r['rms_tracking_error.x1'] for r in serial}) == 8


def test_bench_sweep_section_formats_each_engine():
    from mems_control.tools.bench.sweep import sweep_lines
    res = {'cases': 8, 'ticks_per_case': 200, 'workers': 2, 'identical': True,
           'serial': {'wall_s': 2.0, 'cases_per_s': 4.0, 'first_result_s': 0.3,
                      'case_wall_median_s': 0.25},
           'process': {'wall_s': 4.0, 'cases_per_s': 2.0, 'first_result_s': 3.0,
                       'case_wall_median_s': 0.26},
           'dask': {'skipped': 'No module named distributed'}}
    text = '\n'.join(sweep_lines(res))
    assert 'serial' in text and '4.00' in text and '2.00' in text
    assert 'skipped: No module named distributed' in text and 'True' not in text
    assert text.endswith('tables identical bit for bit (timing columns aside): yes')
    res['identical'] = False
    assert sweep_lines(res)[-1].endswith('NO: the engines computed different tables')
