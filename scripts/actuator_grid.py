#!/usr/bin/env python3
"""Acceptance grid of the microactuator loop, ROS-free, fixed seed, lockstep order.

    python scripts/actuator_grid.py [--step-time 30] [--levels 0.2 0.5 0.7] [--jobs 2]
                                    [--json FILE] [--no-re-small] [--scenarios]

Runs ζ ∈ {0.1, 1, 3} × r_e ∈ {1, 3} with `mems_control.config.actuator_cases.DEFAULTS` (one
configuration for all six cases), then r_e = 0.1 with `RE_SMALL_CONFIG`, and prints per case
the steady RMS error per step (second half of each step), relative overshoot, max |u|, RMS
estimation error of v (whole run, and over the steps' second halves), of q (second halves;
q̂ uses the nominal ζ̂ = 1 of the observer) and contact. Acceptance: no contact; steady RMS
per step ≤ 2e-3 (r_e = 1), ≤ 1.5e-2 (r_e = 3). `--scenarios` also runs the five chapter-like
scenarios of `SCENARIOS` at ζ = 1, r_e = 1.
"""
import argparse
import json
import os
import sys
from concurrent.futures import ProcessPoolExecutor

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..'))

from mems_control.config.actuator_cases import RE_SMALL_CONFIG, SCENARIOS, run_case  # noqa: E402

LIMITS = {1.0: 2e-3, 3.0: 1.5e-2}


def _job(args):
    label, zeta, r_e, levels, step_time, overrides = args
    res = run_case(zeta, r_e, levels=levels, step_time=step_time, overrides=overrides)
    res.pop('out')
    res['label'] = label
    return res


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--step-time', type=float, default=30.0)
    ap.add_argument('--levels', type=float, nargs='+', default=[0.2, 0.5, 0.7])
    ap.add_argument('--jobs', type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument('--json', default=None)
    ap.add_argument('--no-re-small', action='store_true')
    ap.add_argument('--scenarios', action='store_true')
    a = ap.parse_args(argv)
    jobs = [('grid', z, re_, a.levels, a.step_time, None)
            for re_ in (1.0, 3.0) for z in (0.1, 1.0, 3.0)]
    if not a.no_re_small:
        jobs += [('re_small', z, 0.1, a.levels, a.step_time, RE_SMALL_CONFIG)
                 for z in (0.1, 1.0, 3.0)]
    if a.scenarios:
        jobs += [(name, 1.0, 1.0, lv, a.step_time, None) for name, lv in SCENARIOS.items()]
    with ProcessPoolExecutor(max_workers=max(1, a.jobs)) as ex:
        results = list(ex.map(_job, jobs))
    ok_all = True
    hdr = (f'{"case":10s} {"zeta":>5s} {"r_e":>4s} | {"steady RMS per step":^30s} | '
           f'{"overshoot per step":^20s} | {"max|u|":>6s} | {"RMS v_est":>9s} | '
           f'{"v_est ss":>9s} | {"q_est ss":>9s} | contact | pass')
    print(hdr)
    print('-' * len(hdr))
    for r in results:
        lim = LIMITS.get(r['r_e']) if r['label'] == 'grid' else None
        ok = (not r['contact']) and (lim is None or all(v <= lim for v in r['steady_rms']))
        if r['label'] == 'grid':
            ok_all &= ok
        rms = ' '.join(f'{v:9.2e}' for v in r['steady_rms'])
        osh = ' '.join(f'{v:6.3f}' for v in r['overshoot'])
        print(f'{r["label"][:10]:10s} {r["zeta"]:5.1f} {r["r_e"]:4.1f} | {rms:30s} | {osh:20s} | '
              f'{r["max_abs_u"]:6.3f} | {r["rms_v_est"]:9.2e} | {r["rms_v_est_steady"]:9.2e} | '
              f'{r["rms_q_est_steady"]:9.2e} | {str(r["contact"]):7s} | '
              f'{"ok" if ok else "FAIL"}')
    print(f'\nacceptance grid: {"PASS" if ok_all else "FAIL"}')
    if a.json:
        with open(a.json, 'w') as fh:
            json.dump(results, fh, indent=1, default=float)
    return 0 if ok_all else 1


if __name__ == '__main__':
    sys.exit(main())
