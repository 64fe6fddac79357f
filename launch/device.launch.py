"""One MEMS device: plant, estimator and controller (and a recorder) in one namespace.

    ros2 launch mems_control device.launch.py [device:=vdp_duffing|microactuator]
        [namespace:=dev1] [params_file:=FILE] [mode:=lockstep|realtime] [duration:=T]
        [seed:=N] [record:=true|false] [bag:=DIR]

`params_file` defaults to the installed config/<device>.yaml. Its node sections (`plant:`,
`estimator:`, `controller:`) are applied as `/**/plant:` … so that they match in any
namespace (sections whose key starts with `/` are kept as they are). `mode`, `duration` and
`seed` override the plant's parameters ('' keeps the file's). The device's time base is the
`clock` topic in its namespace: `/clock` is remapped to `clock` for every node of the device
(use_sim_time consumers included), so devices side by side never share a clock.
`record:=true` adds the `recorder` node, writing every loop topic to the bag `bag`
(default rosbag2_<date>-<time> in the working directory).

The plant starts after the other nodes of its device have announced their topics (so that
sample 0 finds its subscribers: see `plant_start_timeout`). The launch ends when the plant's
process has ended (a lockstep run, or a realtime run with a
duration, once it has finished): the other nodes get `shutdown_grace` wall seconds to take
what is still queued, then they are stopped (SIGINT) and the recorder closes its bag. A node
that exits with a non-zero code ends the launch at once, with the reason.

`runner:=auto` starts the installed executables (lib/mems_control/mems_plant …, found through
the ament index) when there are any, else the modules through this interpreter
(`python -m mems_control.ros.plant_node`: a virtual environment without an ament install);
`runner:=ament` / `runner:=python` choose one.
"""
import os
import re
import sys
import tempfile

import yaml
from launch import LaunchDescription
from launch.actions import (DeclareLaunchArgument, LogInfo, OpaqueFunction,
                            RegisterEventHandler, Shutdown, TimerAction)
from launch.event_handlers import OnProcessExit, OnProcessIO
from launch_ros.actions import Node

PACKAGE = 'mems_control'
DEVICES = ('vdp_duffing', 'microactuator')
MODES = ('lockstep', 'realtime')
RUNNERS = ('auto', 'ament', 'python')
# node name -> (console script, module)
NODES = {'plant': ('mems_plant', 'mems_control.ros.plant_node'),
         'estimator': ('mems_estimator', 'mems_control.ros.estimator_node'),
         'controller': ('mems_controller', 'mems_control.ros.controller_node'),
         'recorder': ('mems_recorder', 'mems_control.ros.recorder_node')}
CONFIG_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'config')
# (name, default, description) of the arguments the fleet shares with a single device
COMMON_ARGUMENTS = (
    ('device', 'vdp_duffing', 'Device model: ' + ' | '.join(DEVICES) + '.'),
    ('params_file', '', 'Parameter file (default: the installed config/<device>.yaml).'),
    ('mode', '', "Plant timing mode: lockstep | realtime ('' keeps the file's)."),
    ('duration', '', "Simulated time to run, 0 unlimited ('' keeps the file's)."),
    ('record', 'false', 'Record every loop topic to a rosbag2 bag: true | false.'),
    ('runner', 'auto', 'How nodes start: auto | ament (lib/mems_control) | python (-m).'),
    ('shutdown_grace', '2.0', 'Wall seconds the nodes get to drain after the plant ends.'),
    ('plant_start_timeout', '300.0', 'Wall seconds to wait for the other nodes to announce '
     'themselves before the plant starts anyway.'),
)
# the line a node logs once it has built its topics (loop nodes: '<node> ready: ...')
READY = re.compile(rb' ready: |recording \d+ topics to ')
ARGUMENTS = COMMON_ARGUMENTS + (
    ('namespace', '', "Namespace of the device ('' for the root)."),
    ('seed', '', "Seed of the plant's noise ('' keeps the file's)."),
    ('bag', '', 'Bag directory of the recorder (default rosbag2_<date>-<time>).'),
)


def declare(arguments):
    return [DeclareLaunchArgument(name, default_value=default, description=text)
            for name, default, text in arguments]


def argument(context, name):
    return context.launch_configurations.get(name, '').strip()


def choice(context, name, choices):
    value = argument(context, name)
    if value not in choices:
        raise ValueError(f'launch argument {name}:={value!r}: expected one of '
                         f'{" | ".join(c or "(empty)" for c in choices)}')
    return value


def flag(context, name):
    return choice(context, name, ('true', 'false')) == 'true'


def number(context, name, kind):
    text = argument(context, name)
    if not text:
        return None
    try:
        return kind(text)
    except ValueError:
        raise ValueError(f'launch argument {name}:={text!r}: expected a number') from None


def params_file(context):
    """Return the parameter file of the launch: `params_file`, else config/<device>.yaml."""
    path = argument(context, 'params_file')
    if not path:
        path = os.path.join(CONFIG_DIR, choice(context, 'device', DEVICES) + '.yaml')
    if not os.path.isfile(path):
        raise ValueError(f'params_file {path}: no such file')
    return os.path.abspath(path)


def for_any_namespace(path):
    """Write `path` with its node sections keyed `/**/NODE`; return the new file's path."""
    with open(path, encoding='utf-8') as fh:
        data = yaml.safe_load(fh)
    if not isinstance(data, dict):
        raise ValueError(f'params_file {path}: expected node sections (NODE: ros__parameters:)')
    out = {(key if str(key).startswith('/') else f'/**/{key}'): value
           for key, value in data.items()}
    fd, name = tempfile.mkstemp(prefix='mems_params_', suffix='.yaml')
    with os.fdopen(fd, 'w', encoding='utf-8') as fh:
        yaml.safe_dump(out, fh, sort_keys=False)
    return name


def file_seed(path):
    """Return the plant's seed in a parameter file (0, the node's default, if it sets none)."""
    with open(path, encoding='utf-8') as fh:
        data = yaml.safe_load(fh) or {}
    seed = 0
    for key, section in data.items():
        if str(key).rpartition('/')[2] == 'plant' and isinstance(section, dict):
            seed = (section.get('ros__parameters') or {}).get('seed', seed)
    return int(seed)


def installed():
    """Return True when the console scripts are installed in lib/mems_control (ament index)."""
    try:
        from ament_index_python.packages import get_package_prefix
        prefix = get_package_prefix(PACKAGE)
    except (ImportError, LookupError, ValueError, OSError):   # OSError: no AMENT_PREFIX_PATH
        return False
    return os.access(os.path.join(prefix, 'lib', PACKAGE, NODES['plant'][0]), os.X_OK)


def runner(context):
    kind = choice(context, 'runner', RUNNERS)
    if kind == 'auto':
        kind = 'ament' if installed() else 'python'
    return kind


def node(kind, name, namespace, parameters):
    """Return a launch_ros Node of `name` in `namespace`, its /clock remapped to `clock`."""
    script, module = NODES[name]
    how = ({'package': PACKAGE, 'executable': script} if kind == 'ament' else
           {'executable': sys.executable, 'arguments': ['-m', module]})
    label = f'{namespace.strip("/")}.{name}' if namespace else name
    return Node(name=name, namespace=namespace, parameters=parameters, exec_name=label,
                remappings=[('/clock', 'clock')], output='screen', **how)


def plant_overrides(context, seed):
    """Return the plant's parameters from the launch arguments mode, duration and `seed`."""
    # a second after the plant's own links match: the estimator -> controller link, which the
    # plant sees only in the graph, has matched too (sample 0 is not held)
    out = {'start_delay': 1.0}
    mode = choice(context, 'mode', ('',) + MODES)
    if mode:
        out['mode'] = mode
    duration = number(context, 'duration', float)
    if duration is not None:
        out['duration'] = duration
    if seed is not None:
        out['seed'] = int(seed)
    return out


def device_nodes(context, kind, path, namespace, seed=None, bag=''):
    """Return the nodes of one device: [plant, estimator, controller (, recorder)].

    `path` is the parameter file as `for_any_namespace` wrote it; `bag` the recorder's output
    ('' for its default), used when the launch argument record is true.
    """
    ns = '/' + namespace.strip('/') if namespace.strip('/') else ''
    record = flag(context, 'record')
    plant = plant_overrides(context, seed)
    if record:       # lockstep: sample 0 waits until the recorder has matched every loop topic
        plant['wait_for_recorder'] = 'recorder'
    # realtime: every node's periodic work on wall time (its 'auto' follows simulated time)
    timing = [{'diagnostics_clock': 'wall'}] if plant.get('mode') == 'realtime' else []
    nodes = [node(kind, 'plant', ns, [path, plant, *timing]),
             node(kind, 'estimator', ns, [path, *timing]),
             node(kind, 'controller', ns, [path, *timing])]
    if record:
        nodes.append(node(kind, 'recorder', ns, [path, {'output': os.path.abspath(bag)}
                                                 if bag else {}]))
    return nodes


def end_handlers(context, plants, nodes):
    """Exit handling: any non-zero exit of `nodes` ends the launch; so does every plant's end."""
    grace = number(context, 'shutdown_grace', float) or 0.0
    running = {id(n) for n in plants}
    ours = {id(n) for n in nodes}
    ending = []

    def on_exit(event, _context):
        if id(event.action) not in ours:
            return None
        name, code = event.action.node_name, event.returncode
        if code != 0:
            return [LogInfo(msg=f'{name} exited with code {code}'),
                    Shutdown(reason=f'{name} exited with code {code}')]
        running.discard(id(event.action))
        if running or ending:
            return None
        ending.append(True)
        return [TimerAction(period=grace, actions=[Shutdown(reason='the plant(s) finished')])]
    return [RegisterEventHandler(OnProcessExit(on_exit=on_exit))]


def plant_after_the_others(context, plants, others):
    """Start each plant once the other nodes of its device have announced their topics.

    `others[i]` are the nodes of `plants[i]`'s device. The estimator, the controller (and the
    recorder) then subscribe before the plant's first sample; after `plant_start_timeout`
    seconds the plants that still wait start anyway.
    """
    timeout = number(context, 'plant_start_timeout', float) or 0.0
    started = set()
    actions = []

    def start(plant):
        if id(plant) in started:
            return []
        started.add(id(plant))
        return [plant]

    for plant, nodes in zip(plants, others):
        waiting = {id(n) for n in nodes}

        def on_output(event, plant=plant, waiting=waiting):
            if id(event.action) in waiting and READY.search(event.text):
                waiting.discard(id(event.action))
                if not waiting:
                    return start(plant)
            return None
        actions += [RegisterEventHandler(OnProcessIO(on_stdout=on_output, on_stderr=on_output))]

    def late(_context):
        return [a for p in plants for a in start(p)]
    return actions + [TimerAction(period=timeout, actions=[OpaqueFunction(function=late)])]


def launch_device(context):
    kind = runner(context)
    path = for_any_namespace(params_file(context))
    nodes = device_nodes(context, kind, path, argument(context, 'namespace'),
                         number(context, 'seed', int), argument(context, 'bag'))
    return (end_handlers(context, nodes[:1], nodes)
            + plant_after_the_others(context, nodes[:1], [nodes[1:]]) + nodes[1:])


def generate_launch_description():
    return LaunchDescription(declare(ARGUMENTS) + [OpaqueFunction(function=launch_device)])
