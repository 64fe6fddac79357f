"""`mems replay BAG`: an estimator run offline over a recorded run, scored on its true_state.

    mems replay runs/vdp_duffing-…  --set estimator.theta=0.05
    mems replay BAG --method ekf --set estimator.Q='[1e-5, 1e-5, 1e-5, 1e-5]'

The estimator's parameters are the `estimator` section of the run's params.yaml (beside the
bag, or --params FILE), else of config/<model>.yaml (config/vdp_duffing.yaml for the coupled
MEMS), then --method and the --set overrides. It is built by the estimator node itself
(`EstimatorNode`, in a private context, never spun): same defaults, same validation, same
construction as in the loop. It is then fed what the live node was fed: every recorded
measurement in stamp order, as `est.step(t, y, u_prev)` with u_prev the recorded command
carrying the previous measurement's stamp (0 for the first; the newest earlier command if that
one is missing). With the run's own parameters it reproduces the recorded state_estimate.

This is open loop with respect to the controller: the commands are the recorded ones, so a
different estimator is judged on the same data, not on the loop it would have produced — the
way to tune θ (or Q, R, W) without re-running the loop.
"""
import bisect
import json
import math
import os

import numpy as np

from mems_control.loop.metrics import second_half_rms

REPLAY_NAMESPACE = '/_mems_replay'


def estimator_section(run, params_file=None):
    """(estimator ros__parameters dict, where it came from) for replaying `run`."""
    from mems_control.config.files import config_dir, load_scenario, node_section
    from mems_sim.models import MODELS
    if params_file:
        params, source = load_scenario(params_file), params_file
    elif run.params:
        params, source = run.params, 'params.yaml of the run'
    else:
        model = next((nm for nm, cls in MODELS.items()
                      if tuple(cls.state_names) == tuple(run.names)), None)
        if model is None:
            raise ValueError(f'no model has the states {list(run.names)} of this bag: '
                             'give the parameters with --params FILE')
        path = os.path.join(config_dir(), f'{model}.yaml')
        if not os.path.isfile(path):
            raise ValueError(f'no params.yaml beside the bag and no {path}: give --params FILE')
        params, source = load_scenario(path), path
    if not isinstance(params, dict) or 'estimator' not in params:
        raise ValueError(f'{source}: no estimator section')
    section = node_section(params, 'estimator')      # its own section and `/**`
    return section, source


def apply_estimator_overrides(section, assignments, method=None):
    """--set estimator.PARAM=VALUE (or PARAM=VALUE) and --method onto `section`."""
    from mems_control.tools.session import apply_overrides
    wrapped = {'estimator': {'ros__parameters': section}}
    items = []
    for item in assignments or ():
        key = item.partition('=')[0]
        if '.' not in key:
            item = 'estimator.' + item
        elif key.partition('.')[0] != 'estimator':
            raise ValueError(f'--set {item!r}: replay runs the estimator only; use '
                             'estimator.PARAM=VALUE')
        items.append(item)
    apply_overrides(wrapped, items)
    if method:
        section['method'] = method
    return section


def _flatten(d, prefix=''):
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f'{prefix}{k}.'))
        else:
            out[f'{prefix}{k}'] = v
    return out


def _ros_value(v):
    """Convert a YAML value to what rclpy's Parameter accepts (mixed int/float lists → floats)."""
    if isinstance(v, list) and v and all(isinstance(e, (int, float)) and not isinstance(e, bool)
                                         for e in v) and any(isinstance(e, float) for e in v):
        return [float(e) for e in v]
    return v


def build_estimator(section):
    """Build the estimator from `section` as `EstimatorNode` does.

    Returns (estimator, estimate names, measured names, output); `output(step_result)` is what
    the node publishes (the flatness observer publishes more than its step's result).
    ValueError with the node's own message when a parameter is invalid.
    """
    import rclpy
    from rclpy.parameter import Parameter
    from rclpy.signals import SignalHandlerOptions

    from mems_control.ros.estimator_node import EstimatorNode
    from mems_control.config.schema import ConfigError
    context = rclpy.context.Context()
    rclpy.init(args=[], context=context, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        overrides = []
        for k, v in _flatten(section).items():
            try:
                overrides.append(Parameter(k, value=_ros_value(v)))
            except (TypeError, ValueError) as exc:
                raise ValueError(f'estimator parameter {k}={v!r}: {exc}') from None
        node = EstimatorNode(context=context, namespace=REPLAY_NAMESPACE,
                             parameter_overrides=overrides, start_parameter_services=False,
                             enable_rosout=False)
        output = getattr(node, '_output', None) or (lambda x_hat: x_hat)
        return node.est, tuple(node.state_names), tuple(node.measured), output
    except ConfigError as exc:
        raise ValueError(str(exc)) from None
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.shutdown(context=context)


def replay(run, est, measured=None, names=None, output=None):
    """Feed `est` the recorded measurements as the estimator node did.

    Returns a dict: stamps_ns (processed), x_hat (rows, the run's state names),
    missing_commands, failures. `names`: what `output(est.step(...))` holds (default: the run's
    states).
    """
    if measured is not None and tuple(measured) != tuple(run.measured):
        raise ValueError(f'the estimator measures {list(measured)} but the bag holds '
                         f'{list(run.measured)}')
    names = tuple(names or run.names)
    missing_names = [nm for nm in run.names if nm not in names]
    if missing_names:
        raise ValueError(f'the estimator estimates {list(names)}, not the states '
                         f'{missing_names} of the bag')
    pick = [names.index(nm) for nm in run.names]
    output = output or (lambda x_hat: x_hat)
    cmd_stamps = sorted(run.commands)
    stamps, rows = [], []
    prev, missing, failures = None, 0, 0
    for k, t_ns in enumerate(run.meas_ns.tolist()):
        if prev is None:
            u_prev = 0.0
        elif prev in run.commands:
            u_prev = run.commands[prev]
        else:                      # the node would use the last command it received
            missing += 1
            i = bisect.bisect_left(cmd_stamps, t_ns)
            u_prev = run.commands[cmd_stamps[i - 1]] if i else 0.0
        try:
            x_hat = est.step(t_ns * 1e-9, run.y[k], u_prev)
        except (ValueError, np.linalg.LinAlgError):
            failures += 1
            continue
        prev = t_ns
        x_hat = np.asarray(output(x_hat), dtype=float)[pick]
        if not np.all(np.isfinite(x_hat)):
            failures += 1
            continue
        stamps.append(t_ns)
        rows.append(x_hat.copy())
    n = len(run.names)
    return {'stamps_ns': np.array(stamps, dtype=np.int64),
            'x_hat': np.array(rows).reshape(-1, n), 'missing_commands': missing,
            'failures': failures}


def score(run, result):
    """Score the replay and the recorded estimate: RMS estimation errors (second half).

    On the stamps where the replay, the recording and the truth all exist; and their
    difference.
    """
    n = len(run.names)
    keep = [i for i, s in enumerate(result['stamps_ns'].tolist())
            if s in run.truth and s in run.estimates]
    stamps = result['stamps_ns'][keep]
    if stamps.size == 0:
        raise ValueError('no stamp has a replayed estimate, a recorded estimate and a true state')
    t = stamps.astype(float) * 1e-9
    x = np.array([run.truth[s] for s in stamps.tolist()]).reshape(-1, n)
    rec = np.array([run.estimates[s] for s in stamps.tolist()]).reshape(-1, n)
    rep = result['x_hat'][keep]
    err_rep, err_rec = x - rep, x - rec
    return {
        't': t, 'err_replay': err_rep, 'err_recorded': err_rec,
        'rms_replay': dict(zip(run.names, map(float, second_half_rms(err_rep, t)))),
        'rms_recorded': dict(zip(run.names, map(float, second_half_rms(err_rec, t)))),
        'max_abs_diff_to_recorded': float(np.max(np.abs(rep - rec))),
        'steps': int(result['stamps_ns'].size),
    }


def cmd_replay(args):
    from mems_control.tools.bag_io import read_run
    run = read_run(args.bag, args.namespace)
    section, source = estimator_section(run, args.params)
    section = apply_estimator_overrides(section, args.set, args.method)
    est, names, measured, output = build_estimator(section)
    result = replay(run, est, measured, names, output)
    s = score(run, result)
    print(f'replay of {run.bag} (namespace {run.namespace}): method {section.get("method")}, '
          f'parameters from {source}' + (f', overrides {args.set}' if args.set else ''))
    print(f'\n{"state":<8}{"RMS est. replay":>17}{"RMS est. recorded":>19}'
          f'{"":>3}(x − x̂, second half)')
    for nm in run.names:
        tag = '  measured' if nm in run.measured else ''
        print(f'{nm:<8}{s["rms_replay"][nm]:>17.6f}{s["rms_recorded"][nm]:>19.6f}{tag}')
    print(f'\nsteps {s["steps"]}  failures {result["failures"]}  missing commands '
          f'{result["missing_commands"]}  max |x̂ replay − x̂ recorded| '
          f'{s["max_abs_diff_to_recorded"]:.3g}')
    out = {'bag': run.bag, 'namespace': run.namespace, 'parameters_from': source,
           'overrides': args.set or [], 'estimator': _jsonable(section),
           'rms_estimation_error_replay': s['rms_replay'],
           'rms_estimation_error_recorded': s['rms_recorded'],
           'max_abs_diff_to_recorded': s['max_abs_diff_to_recorded'], 'steps': s['steps'],
           'failures': result['failures'], 'missing_commands': result['missing_commands']}
    if args.json:
        with open(args.json, 'w', encoding='utf-8') as fh:
            json.dump(out, fh, indent=2)
    if args.out:
        from mems_control.tools.report import replay_figure, save_figures
        paths = save_figures({'replay_estimation_error': replay_figure(run, s)}, args.out)
        for p in paths:
            print(f'  {p}')
    finite = all(math.isfinite(v) for v in s['rms_replay'].values())
    return 0 if finite and result['failures'] == 0 else 1


def _jsonable(section):
    return json.loads(json.dumps(section, default=str))
