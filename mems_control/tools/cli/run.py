"""`mems run SCENARIO`: a closed-loop run of a scenario, its summary on the terminal.

The loop runs through the topics in one process (`mems_control.tools.session`), or with
--offline without ROS at all; the run folder gets params.yaml, metrics.json and (unless
--no-record) the bag and the report drawn from it.
"""
import os
import sys
import time

from mems_control.tools.session import prepare_params, run_closed_loop, run_offline_to
from mems_control.tools.summary import format_summary


class Progress:
    """A one-line progress bar on a terminal; silent otherwise."""

    def __init__(self, total, stream=sys.stderr):
        self.total, self.stream = total, stream
        self.enabled = stream.isatty() and total > 0
        self.last = -1

    def __call__(self, done):
        """Show `done` of `total`."""
        if not self.enabled:
            return
        pct = int(100 * min(done / self.total, 1.0))
        if pct != self.last:
            self.last = pct
            bar = '#' * (pct // 4)
            self.stream.write(f'\r[{bar:<25}] {pct:3d}%')
            self.stream.flush()

    def close(self):
        """End the bar's line."""
        if self.enabled:
            self.stream.write('\n')


def cmd_run(args):
    """`mems run`: 0 when the run's values are finite."""
    if getattr(args, 'offline', False) and args.realtime:
        raise ValueError('--offline runs in lockstep: it cannot be --realtime')
    params = prepare_params(args.scenario, args.duration, args.realtime, args.set)
    name = os.path.splitext(os.path.basename(args.scenario))[0]
    out = args.out or os.path.join('runs', f'{name}-{time.strftime("%Y%m%d-%H%M%S")}')
    if getattr(args, 'offline', False):
        metrics, _ = run_offline_to(params, out)
    else:
        progress = Progress(params['plant']['ros__parameters']['duration'])
        try:
            metrics, _ = run_closed_loop(params, out, executor=args.executor,
                                         record=not getattr(args, 'no_record', False),
                                         storage=getattr(args, 'storage', None) or 'mcap',
                                         progress=progress)
        finally:
            progress.close()
    print(format_summary(metrics, out))
    return 0 if metrics['finite'] else 1
