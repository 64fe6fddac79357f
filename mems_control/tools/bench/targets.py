"""The bench's targets and whether a run meets them."""

TARGETS = {
    'riccati_speedup': 8.0,            # × scipy, median
    'riccati_residual': 1e-9,
    'lockstep_steps_per_s': 5000.0,
    'realtime_in_time': 0.99,          # at 1 kHz
    'realtime_p99_us': 1500.0,
    'fleet_8x250hz_min_in_time': 0.99,     # every device of 8 at 250 Hz
    'fleet_8x250hz_p99_us': 2000.0,        # the worst device's p99
}


def median_realtime(runs, rate, executor):
    """Return the run of that rate and executor with the median in-time fraction.

    The lower middle one of an even number; None if there is no such run.
    """
    same = sorted((r for r in runs if r['rate_hz'] == rate and r['executor'] == executor),
                  key=lambda r: r['in_time_fraction'] or 0.0)
    return same[(len(same) - 1) // 2] if same else None


def targets(res):
    """Each target: value, target, met."""
    out = {}
    ric = res['riccati']
    out['riccati_speedup'] = {'value': ric['ratio_median'], 'target': TARGETS['riccati_speedup'],
                              'met': ric['ratio_median'] >= TARGETS['riccati_speedup']}
    out['riccati_residual'] = {'value': ric['max_rel_residual'],
                               'target': TARGETS['riccati_residual'],
                               'met': ric['max_rel_residual'] <= TARGETS['riccati_residual']}
    out['riccati_psd'] = {'value': f"{ric['n_psd_verified']}/{ric['n_ok']}",
                          'target': 'all', 'met': ric['n_psd_verified'] == ric['n_ok']}
    ls = res['lockstep']
    core = ls['core_fast']['steps_per_s']
    ros = ls['ros_full']['steps_per_s']
    t = TARGETS['lockstep_steps_per_s']
    out['lockstep_offline_steps_per_s'] = {'value': core, 'target': t, 'met': core >= t}
    out['lockstep_topics_steps_per_s'] = {'value': ros, 'target': t, 'met': ros >= t}
    if 'floor' in ls:      # the floor's time per step plus the offline loop's: an upper bound
        bound = 1.0 / (1.0 / ls['floor']['steps_per_s'] + 1.0 / core)
        out['lockstep_topics_upper_bound'] = {'value': bound, 'target': t, 'met': bound >= t}
    rt = median_realtime(res.get('realtime', ()), 1000.0, 'events')
    if rt:
        r = rt
        p99 = r['latency']['p99_us']
        out['realtime_1khz_in_time'] = {'value': r['in_time_fraction'],
                                        'target': TARGETS['realtime_in_time'],
                                        'met': (r['in_time_fraction'] or 0) >=
                                        TARGETS['realtime_in_time']}
        out['realtime_1khz_p99_us'] = {'value': p99, 'target': TARGETS['realtime_p99_us'],
                                       'met': (p99 is not None
                                               and p99 <= TARGETS['realtime_p99_us'])}
    out.update(fleet_targets(res.get('fleet', ())))
    if 'soak' in res:
        growth = {k: v['rss_growth_kb'] for k, v in res['soak']['nodes'].items()}
        out['soak_rss_growth_kb'] = {'value': growth, 'target': '<= 1% of RSS',
                                     'met': all(g is not None and g <= 0.01 * v['rss_warm_kb']
                                                for g, v in zip(growth.values(),
                                                                res['soak']['nodes'].values()))}
    return out


def fleet_targets(points):
    """Return the fleet's targets: 8 devices at 250 Hz, one process per role, staggered."""
    point = next((p for p in points if p['devices'] == 8 and p['rate_hz'] == 250.0
                  and p['layout'] == 'role' and p['stagger']), None)
    if point is None:
        return {}
    it, p99 = point.get('in_time_min'), point.get('p99_us_max')
    t_it, t_p99 = TARGETS['fleet_8x250hz_min_in_time'], TARGETS['fleet_8x250hz_p99_us']
    return {'fleet_8x250hz_min_in_time': {'value': it, 'target': t_it,
                                          'met': it is not None and it >= t_it},
            'fleet_8x250hz_p99_us': {'value': p99, 'target': t_p99,
                                     'met': p99 is not None and p99 <= t_p99}}
