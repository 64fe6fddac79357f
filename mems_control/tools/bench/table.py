"""The bench's results as plain-text tables (truth values as yes/no)."""
from mems_control.tools.summary import yes_no


def _f(v, fmt='.1f'):
    """`v` formatted, '-' for None."""
    return '-' if v is None else format(v, fmt)


def format_riccati_table(res):
    """Format the Riccati section as text (also `scripts/bench_riccati.py`'s output)."""
    rows = [('scipy solve_continuous_are', res['scipy_median_us'], res['scipy_p99_us'], 1.0)]
    if 'robust_median_us' in res:
        rows.append(('solve_hinf_care (scipy+verify)', res['robust_median_us'],
                     res['robust_p99_us'], res['scipy_median_us'] / res['robust_median_us']))
    rows.append(('PerTickRiccatiSolver.solve', res['pertick_median_us'], res['pertick_p99_us'],
                 res['ratio_median']))
    lines = [f"{'method':<32}{'median us':>11}{'p99 us':>11}{'speed-up':>10}"]
    lines += [f'{name:<32}{med:>11.1f}{p99:>11.1f}{ratio:>9.1f}x'
              for name, med, p99, ratio in rows]
    c = res['counters']
    lines.append(f"problems {res['n_problems']}, ok {res['n_ok']}, P>=0 verified "
                 f"{res['n_psd_verified']}, compared {res['n_compared']}, scipy raised "
                 f"{res['n_scipy_raised']}")
    lines.append(f"max rel residual {res['max_rel_residual']:.2e}   "
                 f"max rel disagreement vs scipy {res['max_rel_disagreement']:.2e}")
    lines.append('counters: ' + ', '.join(f'{k}={v}' for k, v in c.items()))
    return '\n'.join(lines)


def _cell(stats):
    """' median /    p99' of a {'median_us', 'p99_us'} entry, 18 columns."""
    return f"{_f(stats['median_us']):>9} /{_f(stats['p99_us']):>7}"


def _machine_lines(m):
    return [f"machine: {m.get('cpu')}, {m['cpus']} cores, load {m.get('load_average')}; "
            f"Python {m['python']}, numpy {m['numpy']}, scipy {m['scipy']}, numba "
            f"{m.get('numba')}, rclpy "
            f"{m['rclpy']}, {m['rmw']}", '']


def _riccati_lines(ric, r1):
    return [f"per-tick Riccati (6.111), {ric['source']}",
            '  ' + format_riccati_table(ric).replace('\n', '\n  '),
            f"  {r1['source']}: per-tick {r1['pertick_median_us']:.1f} us (p99 "
            f"{r1['pertick_p99_us']:.1f}) vs scipy {r1['scipy_median_us']:.1f} us: "
            f"{r1['ratio_median']:.1f}x, max residual {r1['max_rel_residual']:.1e}", '']


def _tick_lines(ct, kf):
    return [f"{'tick (median / p99 us)':<44}{'project':>18}{'baseline':>18}{'ratio':>8}",
            f"{'controller tick: per-tick solver | scipy':<44}"
            f"{_cell(ct['pertick'])}{_cell(ct['scipy'])}{ct['ratio_median']:>7.1f}x",
            f"{'H-inf KF step: scalar RK4 | numpy RK4':<44}"
            f"{_cell(kf['hinf_kf'])}{_cell(kf['hinf_kf_generic_rk4'])}"
            f"{kf['ratio_median']:>7.1f}x",
            f"{'  (filterpy EKF step, for reference)':<44}{_cell(kf['ekf_filterpy'])}",
            f"  max |x_hat fast - generic| {kf['max_abs_difference_fast_vs_generic']:.1e}, "
            f"max |u per-tick - scipy| {ct['max_abs_u_difference']:.1e}", '']


_COMPILED_LABELS = {'plant_rk4_period': 'plant RK4 period (10 sub-steps)',
                    'hinf_kf_step': 'H-inf KF step (6.124-6.125)',
                    'riccati_solve': 'per-tick Riccati solve (6.111)',
                    'controller_compute': 'controller compute (Jacobian..u)'}


def _compiled_lines(cp):
    lines = ['', f"{'compiled (numba) | plain path (median / p99 us)':<44}"
                 f"{'compiled':>18}{'plain':>18}{'ratio':>8}  max |diff|"]
    for key, label in _COMPILED_LABELS.items():
        v = cp[key]
        lines.append(f"{label:<44}{_cell(v['compiled'])}{_cell(v['plain'])}"
                     f"{v['ratio_median']:>7.1f}x  {v['max_abs_difference']:.1e}")
    if not cp['compiled_available']:
        lines.append('  (numba not importable or MEMS_NUMBA=0: both columns are the plain '
                     'path)')
    return lines


def _pair(label, a, b):
    """Format a lockstep row: label and two rates in steps/s."""
    return f"{label:<44}{a['steps_per_s']:>18.0f}{b['steps_per_s']:>18.0f}"


def _lockstep_lines(ls):
    lines = ['', f"{'lockstep, one process (steps/s)':<44}{'project':>18}{'baseline':>18}",
             _pair('offline (mems run --offline): compiled | plain', ls['core_fast'],
                   ls['core_plain']),
             _pair('offline: plain | generic numpy RK4', ls['core_plain'], ls['core_generic']),
             _pair('through the topics: full | trivial work', ls['ros_full'],
                   ls['ros_trivial'])]
    if 'ros_full_spin_once' in ls:
        lines.append(_pair('through the topics: future | spin_once loop', ls['ros_full'],
                           ls['ros_full_spin_once']))
    if 'floor' in ls:
        lines.append(_pair('messaging floor, no work: mems run | 3 nodes', ls['floor'],
                           ls['floor_loop_only']))
        bound = 1.0 / (1.0 / ls['floor']['steps_per_s'] + 1.0 / ls['core_fast']['steps_per_s'])
        lines.append(f"  floor {ls['floor']['us_per_step']:.0f} us + offline compute "
                     f"{1e6 / ls['core_fast']['steps_per_s']:.0f} us a step: at most "
                     f"{bound:.0f} steps/s through these topics")
    return lines


def _realtime_lines(runs):
    lines = ['', 'realtime, three processes (qos: '
                 f"{'reliable' if runs[0]['reliable'] else 'best effort'}, depth "
                 f"{runs[0]['qos_depth']})",
             f"{'rate':>6} {'executor':<8}{'achieved':>9}{'in time':>9}"
             f"{'p50 us':>8}{'p99 us':>8}{'max us':>8}  "
             f"{'CPU % plant/est/ctrl':<22}{'RSS MB plant/est/ctrl':<22}"]
    for r in runs:
        nd, lat = r['nodes'], r['latency']
        cpu = '/'.join(_f(100 * (nd.get(k, {}).get('cpu_fraction') or 0), '.0f')
                       for k in ('plant', 'estimator', 'controller'))
        rss = '/'.join(_f(nd.get(k, {}).get('rss_max_kb', 0) / 1024, '.0f')
                       for k in ('plant', 'estimator', 'controller'))
        it = r['in_time_fraction']
        lines.append(f"{r['rate_hz']:>6.0f} {r['executor']:<8}"
                     f"{_f(r['achieved_rate_hz'], '.0f'):>9}"
                     f"{_f(None if it is None else 100 * it, '.1f'):>8}%"
                     f"{_f(lat['p50_us'], '.0f'):>8}{_f(lat['p99_us'], '.0f'):>8}"
                     f"{_f(lat['max_us'], '.0f'):>8}  {cpu:<22}{rss:<22}")
    same = [r for r in runs if r['rate_hz'] == 1000.0 and r['executor'] == 'events']
    if len(same) > 1:
        lines.append(f"  1000 Hz events, {len(same)} runs: in time "
                     + ' / '.join(_f(100 * (r['in_time_fraction'] or 0), '.2f')
                                  for r in same)
                     + ' %, p99 ' + ' / '.join(_f(r['latency']['p99_us'], '.0f')
                                               for r in same)
                     + ' us (targets: the median run and the worst)')
    return lines


def _target_lines(targets):
    lines = ['', 'targets:']
    for name, t in targets.items():
        v = t['value']
        vs = yes_no(v) if isinstance(v, bool) else f'{v:.4g}' if isinstance(v, float) else str(v)
        lines.append(f"  {name:<30}{vs:>14}  target {t['target']!s:<14} "
                     f"{'met' if t['met'] else 'NOT met'}")
    return lines


def format_table(res):
    """Format the benchmark as a plain-text table."""
    lines = _machine_lines(res['machine'])
    lines += _riccati_lines(res['riccati'], res['riccati_1khz'])
    lines += _tick_lines(res['controller_tick'], res['kf_step'])
    if res.get('compiled'):
        lines += _compiled_lines(res['compiled'])
    lines += _lockstep_lines(res['lockstep'])
    if res.get('realtime'):
        lines += _realtime_lines(res['realtime'])
    if 'soak' in res:
        lines += ['', format_soak(res['soak'])]
    if res.get('fleet'):
        from mems_control.tools.bench.fleet import fleet_lines
        lines += fleet_lines(res['fleet'])
    if res.get('sweep'):
        from mems_control.tools.bench.sweep import sweep_lines
        lines += sweep_lines(res['sweep'])
    lines += _target_lines(res['targets'])
    return '\n'.join(ln.rstrip() for ln in lines)


# counters of the nodes' /diagnostics shown beside the rejected inputs in the soak table
SOAK_COUNTS = ('safe_entries', 'safe_entries_lost', 'silent_gaps', 'late_ticks',
               'max_estimate_age_periods', 'clock_resets', 'predictions', 'missing_commands',
               'failures', 'infeasible_ticks', 'parameter_refusals')


def format_soak(s):
    """Format the soak run as text.

    Rate, deadline misses, latency; per node RSS at the start, after the warm-up and at the
    end (growth counted after the warm-up) and the rejected inputs.
    """
    lat = s['latency']
    lines = [f"soak {s['seconds']:g} s at {s['rate_hz']:g} Hz, qos "
             f"{'reliable' if s['reliable'] else 'best effort'} depth {s['qos_depth']}: "
             f"{s['ticks']} ticks, achieved {_f(s['achieved_rate_hz'])} Hz, in time "
             f"{_f(None if s['in_time_fraction'] is None else 100 * s['in_time_fraction'])}% "
             f"({s['command_misses']} deadline misses); sense-to-actuate latency p50 "
             f"{_f(lat['p50_us'], '.0f')} us, p99 {_f(lat['p99_us'], '.0f')} us, max "
             f"{_f(lat['max_us'], '.0f')} us",
             f"  {'node':<11}{'RSS kB: start':>14}{'warm':>8}{'end':>8}{'growth':>8}"
             f"{'kB/min':>8}{'rejected':>10}  counts"]
    diags = s.get('diagnostics', {})
    for k in ('plant', 'estimator', 'controller'):
        v, d = s['nodes'].get(k), diags.get(k, {})
        if not v:
            continue
        counts = ', '.join(f'{key}={val}' for key, val in d.items()
                           if key.startswith('rejected.') or key in SOAK_COUNTS)
        lines.append(f"  {k:<11}{v['rss_first_kb']:>14}{_f(v['rss_warm_kb'], 'd'):>8}"
                     f"{v['rss_last_kb']:>8}{_f(v['rss_growth_kb'], 'd'):>8}"
                     f"{_f(v['rss_slope_kb_per_min'], '.0f'):>8}"
                     f"{d.get('rejected_inputs', '-'):>10}  {counts}")
    if s.get('pauses'):
        p = s['pauses']
        lines.append(f"  the three processes paused together {p['count']} times, "
                     f"{p['pause_s'] * 1e3:g} ms every {p['every_s']:g} s (--pause)")
    kill = s.get('estimator_kill')
    if kill:
        lines.append(f"  every node alive: {s.get('safe_entries_alive')} safe entries; then "
                     f"the estimator killed (SIGKILL): the first safe command heard "
                     f"{_f(kill['kill_to_safe_command_ms'], '.1f')} ms later (wall), stamped "
                     f"{_f(kill['safe_command_stamp_s'], '.3f')} (last command before "
                     f"{_f(kill['last_command_before_kill_s'], '.3f')})")
    return '\n'.join(lines)
