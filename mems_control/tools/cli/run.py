"""`mems run SCENARIO`: a closed-loop run of a scenario, its summary on the terminal.

The loop runs through the topics in one process (`mems_control.tools.session`), or with
--offline without ROS at all; the run folder gets params.yaml, metrics.json and (unless
--no-record) the bag and the report drawn from it.

The whole configuration is checked before anything is built (`check_run_arguments`, then
`config.factories.loop_objects`, the nodes' own checks): a refused value is one line and exit
2. A run through the topics gets a private ROS domain (`tools.domain`) unless --domain is
given, and fails (exit 1) if another process publishes on its loop topics. Ctrl-C (SIGINT) or
SIGTERM ends the run early: what ran is written (metrics.json, the bag closed) and the exit
status is 128 + the signal's number (130 for Ctrl-C).
"""
import os
import sys
import time

from mems_control.tools.session import prepare_params, run_closed_loop, run_offline_to
from mems_control.tools.summary import format_summary

#: rcutils' default console format, behind a carriage return and an erase-line when the
#: progress bar holds the terminal's last line (a node's log line replaces the bar)
LOG_FORMAT = '[{severity}] [{time}] [{name}]: {message}'
ERASE_LINE = '\r\x1b[K'


def _clock(seconds):
    seconds = int(round(seconds))
    return f'{seconds} s' if seconds < 60 else f'{seconds // 60}:{seconds % 60:02d}'


class Progress:
    """The run's progress in simulated time, with the percentage and the ETA.

    On a terminal one bar, redrawn in place; otherwise one line at the start and at every
    tenth of the run.
    """

    def __init__(self, total, stream=sys.stderr, clock=time.monotonic, period=0.1):
        self.total, self.stream, self.clock, self.period = total, stream, clock, period
        self.tty = stream.isatty()
        self.enabled = total > 0
        self.first = None            # (wall time, fraction) of the first call
        self.drawn = self.last_draw = None
        self.decile = -1

    def line(self, t):
        """Return the progress text at simulated time `t`."""
        frac = min(max(t / self.total, 0.0), 1.0)
        now = self.clock()
        if self.first is None:
            self.first = (now, frac)
        t0, f0 = self.first
        eta = ('ETA ' + _clock((now - t0) * (1.0 - frac) / (frac - f0))
               if frac > f0 and now > t0 else 'ETA ?')
        return frac, f'{100 * frac:3.0f}%  t {t:.4g} / {self.total:.4g}  {eta}'

    def __call__(self, t):
        """Show the progress at simulated time `t`."""
        if not self.enabled:
            return
        frac, text = self.line(t)
        if self.tty:
            now = self.clock()
            if self.last_draw is not None and now - self.last_draw < self.period:
                return
            self.last_draw = now
            bar = '#' * int(25 * frac)
            self.stream.write(f'\r[{bar:<25}] {text}\x1b[K')
            self.drawn = True
        else:
            decile = int(10 * frac + 1e-9)
            if decile == self.decile:
                return
            self.decile = decile
            self.stream.write(f'progress {text}\n')
        self.stream.flush()

    def close(self):
        """End the bar's line (once)."""
        if self.drawn:
            self.stream.write('\n')
            self.stream.flush()
        self.drawn = None


def _stderr(text):
    print(text, file=sys.stderr, flush=True)


def check_run_arguments(args):
    """Refuse, with ValueError, what needs no configuration to refuse; the run folder."""
    offline = getattr(args, 'offline', False)
    if offline and args.realtime:
        raise ValueError('--offline runs in lockstep: it cannot be --realtime')
    if args.duration is not None and not args.duration > 0:
        raise ValueError(f'--duration must be > 0 (simulated time units), got {args.duration:g}')
    domain = getattr(args, 'domain', None)
    if domain is not None and not 0 <= domain <= 232:
        raise ValueError(f'--domain must be a ROS domain id in 0..232, got {domain}')
    name = os.path.splitext(os.path.basename(args.scenario))[0]
    out = args.out or os.path.join('runs', f'{name}-{time.strftime("%Y%m%d-%H%M%S")}')
    if os.path.exists(out) and not os.path.isdir(out):
        raise ValueError(f'--out {out}: a file of that name exists; name a folder')
    for held in ('metrics.json', 'bag'):
        if os.path.exists(os.path.join(out, held)):
            raise ValueError(f'--out {out} holds a run already ({held}): choose another '
                             'folder')
    return out


def checked_params(args):
    """Return the run's merged parameters, checked as the nodes will check them.

    ValueError or ConfigError (one line each) for an unknown scenario, malformed YAML, a bad
    --set or a value a node refuses; nothing is built but the loop's plain objects, and only
    once every value passed the nodes' checks (the builds load, maybe compile, the kernels).
    """
    params = prepare_params(args.scenario, args.duration, args.realtime, args.set)
    from mems_control.config.factories import checked_values, loop_objects
    values = checked_values(params)
    _rho_min_in_simulated_time(params, values)
    from mems_control.tools.kernel_cache import announce_compilation
    announce_compilation()
    loop_objects(params)
    return params


#: ρ_min evaluations over a lockstep run whose scenario leaves rho_min_period unset
RHO_MIN_EVALUATIONS = 20


def _rho_min_in_simulated_time(params, values):
    """Give a lockstep run `RHO_MIN_EVALUATIONS` ρ_min points (riccati.png) over its duration.

    rho_min_period's default (20) suits a 1 kHz realtime loop; over the 40 τ of a lockstep
    run it gives two points. Only where the controller has the parameter, its diagnostics run
    on simulated time, and no section of the scenario nor --set gives it; at most the
    parameter's upper bound. The value is in the run's params.yaml.
    """
    from mems_control.config.controller import RHO_MIN_PERIOD_MAX
    from mems_control.config.files import node_parameters
    ctrl = values['controller']
    if (values['plant'].get('mode') != 'lockstep' or 'rho_min_period' not in ctrl
            or ctrl.get('diagnostics_clock') == 'wall'):
        return
    if 'rho_min_period' not in node_parameters(params, 'controller')[0]:
        params['controller']['ros__parameters']['rho_min_period'] = min(
            values['plant']['duration'] / RHO_MIN_EVALUATIONS, RHO_MIN_PERIOD_MAX)


#: counts of a run whose result may be wrong: said on stderr, and the exit status is 1
DOUBTFUL_COUNTS = ('infeasible_ticks', 'rejected_inputs')


def doubts(metrics):
    """Return the counts of `DOUBTFUL_COUNTS` that are not zero, as 'N name' strings."""
    return [f'{metrics[k]} {k.replace("_", " ")}' for k in DOUBTFUL_COUNTS if metrics.get(k)]


def exit_status(metrics):
    """Return 128 + signal after an interrupted run, 1 if not finite or doubtful, else 0.

    Doubtful: infeasible ticks (no stabilizing solution of (6.111)) or rejected inputs.
    """
    if metrics.get('stop_reason') == 'interrupted':
        return 128 + int(metrics.get('signal') or 2)
    return 0 if metrics['finite'] and not doubts(metrics) else 1


def cmd_run(args):
    """`mems run`: 0 when the run's values are finite (see `exit_status`)."""
    out = check_run_arguments(args)
    params = checked_params(args)
    progress = Progress(params['plant']['ros__parameters']['duration'])
    try:
        if getattr(args, 'offline', False):
            metrics, _ = run_offline_to(params, out, progress=progress, quiet=False)
        else:
            metrics = _run_through_topics(args, params, out, progress)
    finally:
        progress.close()
    print(format_summary(metrics, out))
    if doubts(metrics):
        _stderr(f'mems: warning: the result may be wrong: {", ".join(doubts(metrics))} '
                '(exit status 1)')
    return exit_status(metrics)


def _run_through_topics(args, params, out, progress):
    from mems_control.tools.domain import claimed_domain, private_environment
    if progress.tty:        # a node's log line takes the bar's line, the bar comes back below
        fmt = os.environ.get('RCUTILS_CONSOLE_OUTPUT_FORMAT', LOG_FORMAT)
        if not fmt.startswith(ERASE_LINE):
            os.environ['RCUTILS_CONSOLE_OUTPUT_FORMAT'] = ERASE_LINE + fmt

    def status(text):
        progress.close()
        _stderr(text)

    def run():
        metrics, _ = run_closed_loop(
            params, out, executor=args.executor, record=not getattr(args, 'no_record', False),
            storage=getattr(args, 'storage', None) or 'mcap', progress=progress,
            status=status, exclusive=True)
        return metrics
    domain = getattr(args, 'domain', None)
    if domain is not None:
        os.environ['ROS_DOMAIN_ID'] = str(domain)
        return run()
    with claimed_domain() as private:
        os.environ.update(private_environment(private))
        return run()
