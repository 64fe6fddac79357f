"""A fleet of N devices side by side in one ROS domain, each in its own namespace.

    ros2 launch mems_control fleet.launch.py devices:=4 [device:=vdp_duffing]
        [params_file:=FILE] [mode:=lockstep|realtime] [duration:=T] [seed:=BASE]
        [record:=true bag:=DIR] [prefix:=dev] [process_per:=node|role]

Device i (1 … N) runs in namespace /<prefix>i (/dev1, /dev2, …) with the one parameter file
(its node sections applied in any namespace) and the plant seed BASE + i − 1 (BASE: the
file's plant seed unless `seed` is given), so /dev1 runs exactly as a single device with that
file. Each device has its own clock (`/devI/clock`) and, with `record:=true`, its own bag
DIR/devI (DIR default mems_fleet_<date>-<time>). The launch ends when every plant has ended
(the other arguments as in device.launch.py).

`process_per:=node` (the default) starts each node in its own process (3N, or 4N with the
recorders); `process_per:=role` starts one `mems_fleet` process per role, hosting that role's
node of every device on one executor (the plants, the estimators, the controllers, the
recorders: 3 or 4 processes), the plants' process once the others have built all their nodes.
The devices, their parameters, seeds, clocks and bags are the same either way (docs/fleet.md).
"""
import importlib.util
import os
import sys
import time

from launch import LaunchDescription
from launch.actions import OpaqueFunction, RegisterEventHandler, TimerAction
from launch.event_handlers import OnProcessIO
from launch_ros.actions import Node


def _device_module():
    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), 'device.launch.py')
    spec = importlib.util.spec_from_file_location('mems_control_device_launch', path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


device = _device_module()
ARGUMENTS = device.COMMON_ARGUMENTS + (
    ('devices', '2', 'Number of devices (namespaces /<prefix>1 … /<prefix>N).'),
    ('prefix', 'dev', 'Namespace prefix of the devices.'),
    ('seed', '', "Base seed: device i gets seed + i - 1 ('' : the file's plant seed)."),
    ('bag', '', 'Folder of the bags DIR/<prefix>i (default mems_fleet_<date>-<time>).'),
    ('process_per', 'node', 'node: a process per node | role: one mems_fleet process per '
     'role for all devices.'),
)
FLEET = ('mems_fleet', 'mems_control.ros.fleet')     # console script, module
FLEET_READY = b'fleet ready: '      # what a mems_fleet process logs once its nodes exist


def launch_fleet(context):
    count = device.number(context, 'devices', int)
    if count is None or count < 1:
        raise ValueError(f'launch argument devices:={device.argument(context, "devices")!r}: '
                         'expected a positive integer')
    prefix = device.argument(context, 'prefix').strip('/')
    if not prefix:
        raise ValueError('launch argument prefix: must not be empty')
    kind = device.runner(context)
    source = device.params_file(context)
    path = device.for_any_namespace(source)
    base = device.number(context, 'seed', int)
    base = device.file_seed(source) if base is None else base
    root = device.argument(context, 'bag') or time.strftime('mems_fleet_%Y_%m_%d-%H_%M_%S')
    if device.choice(context, 'process_per', ('node', 'role')) == 'role':
        return fleet_per_role(context, kind, path, count, prefix, base, root)
    plants, others, nodes = [], [], []
    for i in range(1, count + 1):
        ns = f'{prefix}{i}'
        own = device.device_nodes(context, kind, path, ns, base + i - 1,
                                  os.path.join(root, ns))
        plants.append(own[0])
        others.append(own[1:])
        nodes += own
    return (device.end_handlers(context, plants, nodes)
            + device.plant_after_the_others(context, plants, others)
            + [n for group in others for n in group])


def fleet_process(kind, role, options, parameters):
    """Return the mems_fleet process of `role` (the options after --role ROLE)."""
    how = ({'package': device.PACKAGE, 'executable': FLEET[0], 'arguments': []}
           if kind == 'ament' else {'executable': sys.executable, 'arguments': ['-m', FLEET[1]]})
    how['arguments'] += ['--role', role, *options]
    return Node(parameters=parameters, exec_name=f'fleet.{role}', output='screen', **how)


def fleet_per_role(context, kind, path, count, prefix, base, root):
    """One process per role; the plants' process starts once the others logged FLEET_READY."""
    record = device.flag(context, 'record')
    plant = device.plant_overrides(context, None)
    if record:
        plant['wait_for_recorder'] = 'recorder'
    timing = [{'diagnostics_clock': 'wall'}] if plant.get('mode') == 'realtime' else []
    devices = ['--devices', str(count), '--prefix', prefix]
    others = [fleet_process(kind, role, devices, [path, *timing])
              for role in ('estimator', 'controller')]
    if record:
        others.append(fleet_process(kind, 'recorder', devices + ['--bag', os.path.abspath(root)],
                                    [path]))
    plants = fleet_process(kind, 'plant', devices + ['--seed', str(base)], [path, plant, *timing])
    waiting, started = {id(n) for n in others}, []

    def start():
        if started:
            return []
        started.append(True)
        return [plants]

    def on_output(event):
        if id(event.action) in waiting and FLEET_READY in event.text:
            waiting.discard(id(event.action))
            if not waiting:
                return start()
        return None
    timeout = device.number(context, 'plant_start_timeout', float) or 0.0
    return (device.end_handlers(context, [plants], others + [plants])
            + [RegisterEventHandler(OnProcessIO(on_stdout=on_output, on_stderr=on_output)),
               TimerAction(period=timeout, actions=[OpaqueFunction(
                   function=lambda _context: start())])]
            + others)


def generate_launch_description():
    return LaunchDescription(device.declare(ARGUMENTS)
                             + [OpaqueFunction(function=launch_fleet)])
