"""The config layer and the offline loop import and run where no ROS package can be imported.

A fresh interpreter whose import hook refuses rclpy and the message packages (`run_blocked`)
imports every module of `mems_control.config` and `mems_control.tools.offline`, builds the
loop objects of both devices and runs a short offline loop.
"""

CODE = '''
import importlib, json, pkgutil, sys
import mems_control.config as config
import mems_control.tools.offline as offline
from mems_control.config.factories import loop_objects
from mems_control.config.files import load_scenario
names = [m.name for m in pkgutil.iter_modules(config.__path__, 'mems_control.config.')]
for name in names:
    importlib.import_module(name)
ticks = {}
for scenario in ('vdp_duffing', 'microactuator'):
    params = load_scenario(scenario)
    params['plant']['ros__parameters']['duration'] = 0.05
    loop_objects(params)
    ticks[scenario] = offline.run_offline(params)[0]['ticks']
ros = sorted(m for m in sys.modules if m.split('.')[0] in ('rclpy', 'rcl_interfaces'))
print(json.dumps({'modules': names, 'ticks': ticks, 'ros': ros}))
'''


def test_config_and_offline_need_no_ros(run_blocked):
    out = run_blocked(CODE)
    assert 'mems_control.config.factories' in out['modules']
    assert 'mems_control.config.actuator_cases' in out['modules']
    assert out['ticks'] == {'vdp_duffing': 5, 'microactuator': 50}
    assert out['ros'] == []
