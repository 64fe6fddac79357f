"""`mems compare RUN RUN...`: several recorded runs side by side, one table, overlaid figures.

    mems run vdp_duffing --out runs/hinf
    mems run vdp_duffing --out runs/lqr --set controller.method=lqr
    mems compare runs/hinf runs/lqr

Each RUN is a run folder or a bag (`mems_control.tools.bag_io.find_bag`). The columns are labelled
by --label, else by the parameters in which the runs' params.yaml differ (e.g.
`controller.method=lqr`), else by folder name. Writes compare.json, compare.md and the
figures of `mems_control.tools.report.compare_figures` to --out. Exit 1 when a run stopped
before its duration (interrupted, contact: the metrics.json of its folder, else its bag).
"""
import json
import os
import time


def _flatten(d, prefix=''):
    out = {}
    for k, v in (d or {}).items():
        key = f'{prefix}{k}'
        if isinstance(v, dict):
            out.update(_flatten(v, key + '.'))
        else:
            out[key] = v
    return out


def auto_labels(runs):
    """Labels from the parameters that differ between the runs (node.param=value)."""
    folders = [os.path.basename(os.path.dirname(r.bag.rstrip('/'))) or r.bag for r in runs]
    flat = [{k.replace('.ros__parameters', ''): v for k, v in _flatten(r.params).items()}
            for r in runs]
    if all(flat):
        keys = sorted(set().union(*flat))
        diff = [k for k in keys if len({json.dumps(f.get(k), default=str) for f in flat}) > 1
                and not k.startswith('plant.duration')]
        # a parameter set in every node (input_mode, model physics) is shown once
        shown, seen = [], set()
        for k in diff:
            leaf = k.partition('.')[2]
            vals = tuple(json.dumps(f.get(k), default=str) for f in flat)
            if (leaf, vals) not in seen:
                seen.add((leaf, vals))
                shown.append(k)
        if shown and len(shown) <= 3:
            leaves = [k.partition('.')[2] for k in shown]
            short = {k: (leaf if leaves.count(leaf) == 1 and len(shown) > 1 else k)
                     for k, leaf in zip(shown, leaves)}
            labels = [', '.join(f'{short[k]}={f.get(k)}' for k in shown) for f in flat]
            if len(set(labels)) == len(labels):
                return labels
    if len(set(folders)) == len(folders):
        return folders
    return [f'run {i + 1}' for i in range(len(runs))]


def run_stop_reason(run):
    """Return the stop_reason of the run folder's metrics.json (`mems run`), else the bag's."""
    path = os.path.join(os.path.dirname(os.path.abspath(run.bag)), 'metrics.json')
    try:
        with open(path, encoding='utf-8') as fh:
            return json.load(fh).get('stop_reason')
    except (OSError, ValueError, AttributeError):
        return None


def comparison_table(metrics, labels):
    """Rows (metric, value per run) as strings; and the markdown of the same table.

    Headed by the RMS window and the measured states (`summary.rms_heading`; a 'measured'
    row when the runs measure different states); truth values as yes/no; a run that did not
    end at its duration (e.g. interrupted) marked below the table.
    """
    from mems_control.tools.summary import rms_heading, yes_no
    names = list(metrics[0]['rms_tracking_error'])
    same = len({tuple(m.get('measured') or ()) for m in metrics}) == 1
    head = rms_heading(metrics[0] if same else {**metrics[0], 'measured': None})
    rows = []
    if not same:
        rows.append(('measured', [', '.join(m.get('measured') or ()) or 'none'
                                  for m in metrics]))
    for nm in names:
        rows.append((f'RMS tracking {nm}',
                     [f'{m["rms_tracking_error"].get(nm, float("nan")):.5f}' for m in metrics]))
    for nm in names:
        rows.append((f'RMS estimation {nm}',
                     [f'{m["rms_estimation_error"].get(nm, float("nan")):.5f}' for m in metrics]))
    rows.append(('max |V|', [f'{m["max_abs_voltage"]:.4g}' for m in metrics]))
    for key in ('ticks', 'infeasible_ticks', 'rejected_inputs'):
        rows.append((key.replace('_', ' '), [str(m[key]) for m in metrics]))
    for key in ('contact', 'finite'):
        rows.append((key, [yes_no(m.get(key)) for m in metrics]))
    rows.append(('stop', [m.get('stop_reason') or '?' for m in metrics]))   # '?': unknown
    width = max(12, *(len(lab) for lab in labels)) + 2
    early = [f'{lab} stopped before its duration (stop_reason {m.get("stop_reason")}): its '
             'metrics and figures cover only what ran'
             for lab, m in zip(labels, metrics) if stopped_early(m)]
    text = [head, f'{"":<20}' + ''.join(f'{lab:>{width}}' for lab in labels)]
    text += [f'{name:<20}' + ''.join(f'{v:>{width}}' for v in vals) for name, vals in rows]
    md = [head, '', '| | ' + ' | '.join(labels) + ' |', '|---|' + '---:|' * len(labels)]
    md += [f'| {name.replace("|", chr(92) + "|")} | ' + ' | '.join(vals) + ' |'
           for name, vals in rows]
    text += [f'WARNING {e}' for e in early]
    md += ([''] + [f'**{e}**' for e in early]) if early else []
    return '\n'.join(text), '\n'.join(md)


def stopped_early(metrics):
    """Whether a run ended before its duration (stop_reason other than 'duration')."""
    return metrics.get('stop_reason') not in (None, 'duration')


def compare(sources, out_dir, labels=None, namespace=None):
    """Write compare.json, compare.md and the figures; (table, labels, paths, stopped early)."""
    from mems_control.tools.bag_io import bag_metrics, read_run
    from mems_control.tools.report import compare_figures, run_extras, save_figures
    if len(sources) < 2:
        raise ValueError('compare needs at least two runs')
    runs = [read_run(s, namespace) for s in sources]
    if labels and len(labels) != len(runs):
        raise ValueError(f'{len(labels)} --label for {len(runs)} runs')
    names = {r.names for r in runs}
    if len(names) > 1:
        raise ValueError(f'the runs have different states: {sorted(names)}')
    labels = list(labels) if labels else auto_labels(runs)
    metrics = []
    for r in runs:
        m = bag_metrics(r)
        m.update(run_extras(r))
        m['stop_reason'] = run_stop_reason(r) or m.get('stop_reason')
        metrics.append(m)
    table, md = comparison_table(metrics, labels)
    os.makedirs(out_dir, exist_ok=True)
    with open(os.path.join(out_dir, 'compare.json'), 'w', encoding='utf-8') as fh:
        json.dump({lab: m for lab, m in zip(labels, metrics)}, fh, indent=2)
    with open(os.path.join(out_dir, 'compare.md'), 'w', encoding='utf-8') as fh:
        fh.write(md + '\n\n' + '\n'.join(f'* {lab}: `{r.bag}`' for lab, r in zip(labels, runs))
                 + '\n')
    paths = save_figures(compare_figures(runs, labels), out_dir)
    return table, labels, paths, any(stopped_early(m) for m in metrics)


def cmd_compare(args):
    """`mems compare`: 1 when a run stopped before its duration (its figures are partial)."""
    out = args.out or os.path.join('runs', f'compare-{time.strftime("%Y%m%d-%H%M%S")}')
    table, labels, paths, early = compare(args.runs, out, args.label, args.namespace)
    print(table)
    print(f'\nfolder: {out}')
    for p in paths:
        print(f'  {p}')
    return 1 if early else 0
