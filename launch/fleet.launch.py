"""A fleet of N devices side by side in one ROS domain, each in its own namespace.

    ros2 launch mems_control fleet.launch.py devices:=4 [device:=vdp_duffing]
        [params_file:=FILE] [mode:=lockstep|realtime] [duration:=T] [seed:=BASE]
        [record:=true bag:=DIR] [prefix:=dev]

Device i (1 … N) runs in namespace /<prefix>i (/dev1, /dev2, …) with the one parameter file
(its node sections applied in any namespace) and the plant seed BASE + i − 1 (BASE: the
file's plant seed unless `seed` is given), so /dev1 runs exactly as a single device with that
file. Each device has its own clock (`/devI/clock`) and, with `record:=true`, its own bag
DIR/devI (DIR default mems_fleet_<date>-<time>). The launch ends when every plant has ended
(the other arguments as in device.launch.py).
"""
import importlib.util
import os
import time

from launch import LaunchDescription
from launch.actions import OpaqueFunction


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
)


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


def generate_launch_description():
    return LaunchDescription(device.declare(ARGUMENTS)
                             + [OpaqueFunction(function=launch_fleet)])
