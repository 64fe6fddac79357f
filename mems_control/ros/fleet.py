"""A fleet in one process: the nodes of N devices for one role (or several) on one executor.

    python -m mems_control.ros.fleet --role plant --devices 4 [--prefix dev] [--seed BASE]
        [--stats-file PATH] [--bag DIR] [--no-stagger] [--executor events|single]
        --ros-args --params-file FILE [-p name:=value ...]
    ros2 run mems_control mems_fleet --role estimator --devices 4 --ros-args ...

Device k (1 … N) is the namespace /<prefix>k; each of its nodes has the name of its role
(/dev2/plant, /dev2/estimator, ...) and follows its own plant's clock (`/dev2/clock`; an
absolute /clock is remapped to it, as the launch files do). The parameter files' node
sections (`plant:`, ...) apply to every device; a `/dev2/plant:` section placed after them
applies to device 2 only (rcl reads the sections in file order, the last value wins).
`--seed BASE` gives device k the plant seed BASE + k − 1; `--stats-file` the plant's
stats_file with `{device}` replaced by the device's name (required when N > 1: the files
would overwrite each other); `--bag DIR` the recorder's output DIR/<prefix>k.

Realtime plants start in their slot of the period (`loop.fleet_phase`: device k of n at k/n
of it) unless `--no-stagger`. The process ends when every plant it hosts has finished (roles
without a plant run until SIGINT or SIGTERM). Refused arguments and parameters: one line on
stderr, exit 2.
"""
import argparse
import os
import sys
import tempfile
import time

from mems_control.loop.fleet_phase import slot_delay_ns
from mems_control.ros import runtime
from mems_control.ros.controller_node import ControllerNode
from mems_control.ros.estimator_node import EstimatorNode
from mems_control.ros.plant_node import PlantNode
from mems_control.ros.recorder_node import RecorderNode

ROLES = ('plant', 'estimator', 'controller', 'recorder')
LOOP_ROLES = ('plant', 'estimator', 'controller')
READY = 'fleet ready: '        # logged once every node of the process is built


class FleetPlantNode(PlantNode):
    """A plant of a fleet: a realtime run starts in the device's slot of the period."""

    def __init__(self, slot=None, **kwargs):
        self.slot = slot          # (k, n, origin_ns) or None: start at once
        self._slot_timer = None
        super().__init__(**kwargs)

    def start(self):
        if self.slot is None or self.pacing.lockstep or self.pacing.started:
            return super().start()
        if self._slot_timer is None:
            k, n, origin = self.slot
            wait = slot_delay_ns(self.get_clock().now().nanoseconds, origin,
                                 int(round(1e9 / self.params.values['rate'])), k, n)
            self._slot_timer = self.create_timer(max(wait, 1000) * 1e-9, self._slot_reached)
        return None

    def _slot_reached(self):
        self.destroy_timer(self._slot_timer)
        self._slot_timer = None
        super().start()


def positive_int(text):
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected a positive integer, got {text!r}') from None
    if value < 1:
        raise argparse.ArgumentTypeError(f'expected a positive integer, got {text!r}')
    return value


def role_list(text):
    roles = LOOP_ROLES if text == 'all' else tuple(r.strip() for r in text.split(','))
    bad = [r for r in roles if r not in ROLES]
    if bad or not roles or len(set(roles)) != len(roles):
        raise argparse.ArgumentTypeError(
            f'{text!r}: expected all or a comma-separated list of {", ".join(ROLES)}')
    return roles


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose refusal is one line on stderr and exit 2."""

    def error(self, message):
        runtime.fail(message)


def build_parser():
    p = OneLineParser(prog='mems_fleet', description='The nodes of N devices of one or more '
                      'roles in one process, on one executor.')
    p.add_argument('--role', type=role_list, required=True, help='plant, estimator, '
                   'controller, recorder, a comma-separated list, or all (the three loop '
                   'nodes)')
    p.add_argument('--devices', type=positive_int, required=True, help='number of devices N')
    p.add_argument('--prefix', default='dev', help='namespace prefix: /<prefix>1 … (default '
                   'dev; may hold a parent namespace, e.g. /line2/dev)')
    p.add_argument('--seed', type=int, help='plant seed of device 1; device k gets seed + '
                   'k - 1 (default: each device as its parameter sections say)')
    p.add_argument('--stats-file', help="each plant's stats_file, {device} replaced by the "
                   "device's name (e.g. stats_{device}.json)")
    p.add_argument('--bag', help="folder of the recorders' bags DIR/<prefix>k")
    p.add_argument('--no-stagger', action='store_true', help='start every realtime plant at '
                   'once (default: device k of n in its slot k/n of the period)')
    p.add_argument('--executor', choices=runtime.EXECUTORS, default='events',
                   help='rclpy executor (default: events, the fast one)')
    return p


def check_arguments(opts, ros_args):
    """Refuse (ValueError) options that would make devices overwrite or rename each other."""
    for i, arg in enumerate(ros_args[:-1]):
        if arg in ('-r', '--remap') and ros_args[i + 1].split(':=')[0].rpartition(':')[2] in (
                '__ns', '__node', '__name'):
            raise ValueError(f'{ros_args[i + 1]}: the fleet names its nodes (/<prefix>k/'
                             '<role>): use --prefix for the namespaces')
    if not opts.prefix.strip('/'):
        raise ValueError('--prefix must not be empty')
    if opts.devices > 1 and opts.stats_file and '{device}' not in opts.stats_file:
        raise ValueError(f'--stats-file {opts.stats_file}: put {{device}} in it, or the '
                         f'{opts.devices} plants overwrite one file')
    if opts.seed is not None and not 0 <= opts.seed <= 2 ** 31 - opts.devices:
        raise ValueError(f'--seed {opts.seed}: seeds must lie in 0..2147483647')


def any_namespace_files(ros_args, tmpdir):
    """Return `ros_args` with each parameter file rewritten: node sections as `/**/NODE`.

    A key that starts with `/` (`/dev2/plant`, `/**`) is kept as written.
    """
    import yaml
    from mems_control.config.files import load_params_file
    out = list(ros_args)
    for i, arg in enumerate(ros_args[:-1]):
        if arg == '--params-file':
            data = load_params_file(ros_args[i + 1])
            data = {(key if str(key).startswith('/') else f'/**/{key}'): section
                    for key, section in data.items()}
            path = os.path.join(tmpdir, f'params_{i}.yaml')
            with open(path, 'w', encoding='utf-8') as fh:
                yaml.safe_dump(data, fh, sort_keys=False)
            out[i + 1] = path
    return out


def device_names(prefix, devices):
    """Return the namespaces /<prefix>1 … /<prefix>N."""
    return [f'/{prefix.strip("/")}{k}' for k in range(1, devices + 1)]


def make_nodes(context, roles, devices, prefix='dev', seed=None, stats_file=None, bag=None,
               stagger=True, origin_ns=0):
    """Build the nodes of `roles` for each device: [(namespace, {role: node})].

    The options as on the command line (`--seed`, `--stats-file`, `--bag`, not
    `--no-stagger`); `origin_ns` is the grid of the realtime plants' slots.
    """
    from rclpy.parameter import Parameter
    out = []
    names = device_names(prefix, devices)
    for k, ns in enumerate(names):
        name = ns.rpartition('/')[2]
        common = {'context': context, 'namespace': ns,
                  'cli_args': ['--ros-args', '-r', '/clock:=clock']}
        nodes = {}
        for role in ('controller', 'estimator', 'recorder', 'plant'):   # the plant last
            if role not in roles:
                continue
            over = []
            if role == 'plant':
                if seed is not None:
                    over.append(Parameter('seed', value=seed + k))
                if stats_file:
                    over.append(Parameter('stats_file',
                                          value=stats_file.replace('{device}', name)))
            if role == 'recorder' and bag:
                over.append(Parameter('output', value=os.path.join(bag, name)))
            kwargs = dict(common, parameter_overrides=over)
            if role == 'plant':
                slot = (k, devices, origin_ns) if stagger else None
                nodes[role] = FleetPlantNode(slot=slot, **kwargs)
            else:
                nodes[role] = {'estimator': EstimatorNode, 'controller': ControllerNode,
                               'recorder': RecorderNode}[role](**kwargs)
        out.append((ns, nodes))
    return out


class FleetWatch:
    """What `runtime.spin_until_finished` watches: finished once every plant has finished."""

    def __init__(self, nodes):
        self.nodes = nodes
        self.plants = [n for n in nodes if isinstance(n, PlantNode)]

    @property
    def finished(self):
        return bool(self.plants) and all(p.finished for p in self.plants)

    def create_timer(self, period, callback):
        return self.nodes[0].create_timer(period, callback)

    def destroy_timer(self, timer):
        return self.nodes[0].destroy_timer(timer)


def main(argv=None):
    """Run the fleet process (the `mems_fleet` executable)."""
    argv = sys.argv if argv is None else argv
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    from rclpy.utilities import remove_ros_args

    from mems_control.config.schema import ConfigError
    ros_args = argv[argv.index('--ros-args'):] if '--ros-args' in argv else []
    try:
        runtime.check_params_files(ros_args)
        own = remove_ros_args(argv)[1:]
    except ValueError as exc:
        runtime.fail(str(exc))
    except Exception as exc:  # rcl's argument parser
        runtime.fail(f'invalid ROS arguments: {exc}')
    opts = build_parser().parse_args(own)
    tmpdir = tempfile.mkdtemp(prefix='mems_fleet_')
    try:
        check_arguments(opts, ros_args)
        args = argv[:len(argv) - len(ros_args)] + any_namespace_files(ros_args, tmpdir)
    except ValueError as exc:
        runtime.fail(str(exc))
    if set(opts.role) != {'recorder'}:
        from mems_control.config.factories import load_loop_kernels
        load_loop_kernels()         # before the signals are taken over (see main_for)
    stop = runtime.StopFlag().install()
    context = rclpy.context.Context()
    try:
        rclpy.init(args=args, context=context, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # rcl's own argument errors
        runtime.fail(f'cannot initialize ROS: {exc}')
    nodes, executor = [], None
    try:
        built = make_nodes(context, opts.role, opts.devices, opts.prefix, opts.seed,
                           opts.stats_file, opts.bag, not opts.no_stagger,
                           origin_ns=time.time_ns())
        nodes = [n for _, group in built for n in group.values()]
        executor = runtime.make_executor(opts.executor, context)
        for nd in nodes:
            executor.add_node(nd)
        rclpy.logging.get_logger('fleet').info(
            f'{READY}{opts.devices} devices ({",".join(opts.role)}): '
            f'{built[0][0]} … {built[-1][0]}')
        runtime.freeze_heap()
        runtime.spin_until_finished(executor, FleetWatch(nodes), stop, context)
    except ConfigError as exc:
        runtime.fail(str(exc))
    finally:
        if executor is not None:
            runtime.close_ros(executor, nodes, context)
        else:
            for nd in nodes:
                nd.destroy_node()
            if context.ok():
                rclpy.shutdown(context=context)
        for name in os.listdir(tmpdir):
            os.unlink(os.path.join(tmpdir, name))
        os.rmdir(tmpdir)
    return 0


if __name__ == '__main__':
    main()
