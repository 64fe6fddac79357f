"""The bench's targets and whether a run meets them."""

TARGETS = {
    'riccati_speedup': 8.0,            # × scipy, median
    'riccati_residual': 1e-9,
    'lockstep_steps_per_s': 5000.0,
    'realtime_in_time_median': 0.995,  # at 1 kHz, the median of the repeated runs
    'realtime_in_time_worst': 0.99,    # ... and the worst of them
    'realtime_p99_us': 1500.0,         # ... the median run's latency p99
    'soak_safe_entries': 0,            # 1 kHz soak, every node alive
    'watchdog_dead_to_safe_ms': 10.0,  # kill -9 of the estimator to the safe command, wall
    'lockstep_topics_floor_fraction': 0.8,   # through the topics / (floor + offline) bound
    'fleet_8x250hz_min_in_time': 0.99,     # every device of 8 at 250 Hz
    'fleet_8x250hz_p99_us': 2000.0,        # the worst device's p99
    'hosts_realtime_500hz_in_time': 0.99,  # plant | estimator + controller on two hosts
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
        t = TARGETS['lockstep_topics_floor_fraction']
        out['lockstep_topics_floor_fraction'] = {'value': ros / bound, 'target': t,
                                                 'met': ros / bound >= t}
    out.update(realtime_targets(res.get('realtime', ())))
    out.update(soak_targets(res.get('soak')))
    out.update(fleet_targets(res.get('fleet', ())))
    out.update(hosts_targets(res.get('hosts')))
    if 'soak' in res:
        growth = {k: v['rss_growth_kb'] for k, v in res['soak']['nodes'].items()}
        out['soak_rss_growth_kb'] = {'value': growth, 'target': '<= 1% of RSS',
                                     'met': all(g is not None and g <= 0.01 * v['rss_warm_kb']
                                                for g, v in zip(growth.values(),
                                                                res['soak']['nodes'].values()))}
    return out


def realtime_targets(runs):
    """Return the 1 kHz targets over the repeated EventsExecutor runs (median, worst, p99)."""
    same = [r for r in runs if r['rate_hz'] == 1000.0 and r['executor'] == 'events']
    if not same:
        return {}
    mid = median_realtime(same, 1000.0, 'events')
    worst = min((r['in_time_fraction'] or 0.0) for r in same)
    p99 = mid['latency']['p99_us']
    t_med, t_worst, t_p99 = (TARGETS['realtime_in_time_median'],
                             TARGETS['realtime_in_time_worst'], TARGETS['realtime_p99_us'])
    return {'realtime_1khz_in_time_median': {'value': mid['in_time_fraction'], 'target': t_med,
                                             'met': (mid['in_time_fraction'] or 0) >= t_med},
            'realtime_1khz_in_time_worst': {'value': worst, 'target': t_worst,
                                            'met': worst >= t_worst},
            'realtime_1khz_p99_us': {'value': p99, 'target': t_p99,
                                     'met': p99 is not None and p99 <= t_p99}}


def soak_targets(soak):
    """Return the soak's targets: safe entries with every node alive, kill -9 to safe command."""
    if not soak:
        return {}
    out = {}
    entries = soak.get('safe_entries_alive')
    if entries is not None:
        out['soak_safe_entries'] = {'value': entries, 'target': TARGETS['soak_safe_entries'],
                                    'met': entries <= TARGETS['soak_safe_entries']}
    kill = soak.get('estimator_kill')
    if kill is not None:
        ms, t = kill.get('kill_to_safe_command_ms'), TARGETS['watchdog_dead_to_safe_ms']
        out['watchdog_dead_to_safe_ms'] = {'value': ms, 'target': t,
                                           'met': ms is not None and ms <= t}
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


def hosts_targets(hosts):
    """Return the across-hosts targets: 500 Hz in time; lockstep as on one host, bit for bit."""
    if not hosts or 'skipped' in hosts:
        return {}
    if 'error' in hosts:
        return {name: {'value': None, 'target': target, 'met': False} for name, target in (
            ('hosts_realtime_500hz_in_time', TARGETS['hosts_realtime_500hz_in_time']),
            ('hosts_lockstep_equal', 'bit-identical'))}
    it = hosts['realtime']['in_time_fraction']
    t_it = TARGETS['hosts_realtime_500hz_in_time']
    return {'hosts_realtime_500hz_in_time': {'value': it, 'target': t_it,
                                             'met': it is not None and it >= t_it},
            'hosts_lockstep_equal': {'value': hosts['lockstep']['equal'],
                                     'target': 'bit-identical',
                                     'met': hosts['lockstep']['equal']}}
