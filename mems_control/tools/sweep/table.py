"""The sweep's table (CSV, JSON, Markdown) and its summary.

One row per case: `case`, its values, every metric of metrics.json (dotted names), its wall
time `case_wall_s`, its `error` (empty when it ran to its end) and `met` (every bound met,
when bounds are given). The summary gives per numeric metric the worst (largest) value and
its case, the median and the percentiles (numpy's linear interpolation) over the cases that
have the metric, and how many cases met each bound and all of them.
"""
import csv
import json
import math
import os

import numpy as np

from mems_control.tools.sweep.cases import ROW_WALL

PERCENTILES = (5, 25, 50, 75, 95)
TABLE = 'sweep'      # sweep.csv, sweep.json, sweep.md
SUMMARY = 'summary.json'


def columns(value_names, metric_names, rows, bounds):
    """Return the table's columns: case, values, metrics (probe's order, then any new)."""
    cols = ['case', *value_names, *metric_names]
    seen = set(cols)
    for row in rows:
        for k in row:
            if k not in seen and not k.startswith('_') and k not in (ROW_WALL, 'error'):
                cols.append(k)
                seen.add(k)
    return cols + [ROW_WALL, 'error'] + (['met'] if bounds else [])


def _number(v):
    """Return `v` as a float if it is a real number (not a bool), else None."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    return float(v)


def mark_bounds(rows, bounds):
    """Set each row's 'met': no error, and every bound's metric finite and ≤ its limit."""
    for row in rows:
        if bounds:
            row['met'] = row.get('error') is None and all(
                _meets(row.get(m), limit) for m, limit in bounds)


def _meets(value, limit):
    v = _number(value)
    return v is not None and math.isfinite(v) and v <= limit


def numeric_columns(rows, cols):
    """Return the columns holding a real number (not a bool) in some row."""
    return [c for c in cols if c not in ('case', 'met')
            and any(_number(r.get(c)) is not None and not isinstance(r.get(c), bool)
                    for r in rows)]


def _score(row, bounds, key):
    """Return how bad a case is: inf for an error, else its worst value/limit (or `key`)."""
    if row.get('error') is not None:
        return math.inf
    if bounds:
        return max(_ratio(_number(row.get(m)), limit) for m, limit in bounds)
    v = _number(row.get(key))
    return -math.inf if v is None or math.isnan(v) else v


def _ratio(v, limit):
    if v is None or math.isnan(v):
        return math.inf
    return v / limit if limit > 0 else v - limit


def worst_case(rows, bounds, key):
    """Return the index of the worst case (lowest index on a tie) that has a trajectory.

    Worst: an error first (contact, non-finite), else the largest value/limit over the
    bounds, else the largest `key`. A case whose builder raised has no trajectory: skipped.
    """
    ran = [r for r in rows if 'ticks' in r]
    if not ran:
        return None
    return max(ran, key=lambda r: (_score(r, bounds, key), -r['case']))['case']


def summarize(rows, cols, value_names, bounds, key):
    """Return the summary mapping (JSON-able) of the table's rows."""
    metrics = {}
    for c in numeric_columns(rows, cols):
        if c in value_names:
            continue
        pairs = [(r['case'], _number(r.get(c))) for r in rows]
        pairs = [(i, v) for i, v in pairs if v is not None and math.isfinite(v)]
        if not pairs:
            continue
        vals = np.array([v for _, v in pairs])
        worst = max(pairs, key=lambda p: (p[1], -p[0]))
        entry = {'n': len(pairs), 'min': float(vals.min()), 'max': worst[1],
                 'worst_case': worst[0], 'mean': float(vals.mean())}
        entry.update({f'p{q}': float(v) for q, v in zip(PERCENTILES,
                                                        np.percentile(vals, PERCENTILES))})
        entry['median'] = entry['p50']
        metrics[c] = entry
    failed = [r['case'] for r in rows if r.get('error') is not None]
    out = {'cases': len(rows), 'failed': len(failed), 'failed_cases': failed,
           'worst_case': worst_case(rows, bounds, key),
           'worst_case_rule': 'an error first, else the largest metric/limit over the bounds'
           if bounds else f'an error first, else the largest {key}',
           'bounds': [{'metric': m, 'limit': lim,
                       'met': sum(1 for r in rows if r.get('error') is None
                                  and _meets(r.get(m), lim))} for m, lim in bounds],
           'met_all': sum(1 for r in rows if r.get('met')) if bounds else None,
           'metrics': metrics}
    return out


def _plain(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None if math.isnan(v) else ('inf' if v > 0 else '-inf')
    return v


def write_table(out_dir, rows, cols, summary, meta):
    """Write sweep.csv, sweep.json, sweep.md and summary.json in `out_dir`; return paths."""
    os.makedirs(out_dir, exist_ok=True)
    rows = sorted(rows, key=lambda r: r['case'])
    paths = {k: os.path.join(out_dir, f'{TABLE}.{k}') for k in ('csv', 'json', 'md')}
    with open(paths['csv'], 'w', newline='', encoding='utf-8') as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for r in rows:
            w.writerow(['' if r.get(c) is None else repr(r[c]) if isinstance(r[c], float)
                        else r[c] for c in cols])
    data = {'meta': meta, 'columns': cols, 'summary': summary,
            'rows': [{c: _plain(r.get(c)) for c in cols} for r in rows]}
    with open(paths['json'], 'w', encoding='utf-8') as fh:
        json.dump(data, fh, indent=1)
    with open(os.path.join(out_dir, SUMMARY), 'w', encoding='utf-8') as fh:
        json.dump(summary, fh, indent=2)
    with open(paths['md'], 'w', encoding='utf-8') as fh:
        fh.write(markdown(rows, cols, summary, meta))
    paths['summary'] = os.path.join(out_dir, SUMMARY)
    return paths


def _fmt(v):
    if v is None:
        return ''
    if isinstance(v, float):
        return f'{v:.4g}'
    return str(v).replace('|', '\\|')


def summary_lines(summary, key_metrics):
    """Return the summary as Markdown lines: counts, bounds, and the key metrics' stats."""
    lines = [f"{summary['cases']} cases, {summary['failed']} failed"
             + (f" ({', '.join(map(str, summary['failed_cases']))})" if summary['failed']
                else '')
             + f"; worst case: {summary['worst_case']} ({summary['worst_case_rule']})", '']
    for b in summary['bounds']:
        lines.append(f"- {b['metric']} ≤ {b['limit']:g}: met by {b['met']} of "
                     f"{summary['cases']}")
    if summary['bounds']:
        lines += [f"- all bounds: met by {summary['met_all']} of {summary['cases']}", '']
    stats = ['min', 'p5', 'p25', 'median', 'p75', 'p95', 'max']
    lines += ['| metric | ' + ' | '.join(stats) + ' | worst case |',
              '|---' * (len(stats) + 2) + '|']
    for m in key_metrics:
        s = summary['metrics'].get(m)
        if s:
            lines.append(f'| {m} | ' + ' | '.join(_fmt(s[k]) for k in stats)
                         + f" | {s['worst_case']} |")
    return lines


def key_metrics(summary):
    """Return the metrics worth a line: errors of the loop, voltage, ticks, the bounds'."""
    names = [m for m in summary['metrics']
             if m.startswith(('rms_tracking_error.', 'rms_estimation_error.'))
             or m in ('max_abs_voltage', 'infeasible_ticks', 'ticks')]
    return names + [b['metric'] for b in summary['bounds'] if b['metric'] not in names]


def markdown(rows, cols, summary, meta):
    """Return sweep.md: what ran, the summary, then the table with every column."""
    lines = [f"# sweep of {meta['scenario']}", '', f"`{meta['command']}`", '',
             f"engine {meta['engine']}, {meta.get('wall_s', 0):.1f} s, "
             f"{meta.get('cases_per_s', 0):.3g} cases/s"
             + (' (interrupted: the finished rows only)' if meta.get('interrupted') else ''),
             '', *summary_lines(summary, key_metrics(summary)), '',
             '| ' + ' | '.join(cols) + ' |', '|---' * len(cols) + '|']
    for r in rows:
        lines.append('| ' + ' | '.join(_fmt(r.get(c)) for c in cols) + ' |')
    return '\n'.join(lines) + '\n'


def read_csv(path):
    """Return the rows of a sweep.csv, numbers parsed back (repr round-trips floats)."""
    with open(path, newline='', encoding='utf-8') as fh:
        reader = csv.DictReader(fh)
        return [{k: _parse(v) for k, v in r.items()} for r in reader]


def _parse(text):
    if text == '':
        return None
    if text in ('True', 'False'):
        return text == 'True'
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    return text
