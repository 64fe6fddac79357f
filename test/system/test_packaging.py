"""The ament_python layout: package.xml, setup.cfg and a real `colcon build`.

package.xml must declare what the package and its tests import; the installed `mems_plant` of
a built copy of the package must start and stop cleanly.

The build takes ~5–60 s; every subprocess here is bounded by a timeout, and the tests carry
a `timeout` mark when pytest-timeout is installed.
"""
import ast
import configparser
import glob
import json
import os
import pathlib
import re
import shutil
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ET

import pytest

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
PKG = 'mems_control'
BUILD_TIMEOUT = 600

try:
    import pytest_timeout  # noqa: F401
    slow = pytest.mark.timeout(BUILD_TIMEOUT + 120)
except ImportError:      # no plugin: the subprocess timeouts below bound the test
    def slow(f):
        return f

EXEC_DEPENDS = {'rclpy', 'lifecycle_msgs', 'std_msgs', 'sensor_msgs', 'diagnostic_msgs',
                'rosgraph_msgs', 'rcl_interfaces', 'builtin_interfaces', 'ament_index_python',
                'launch', 'launch_ros', 'python3-numpy', 'python3-scipy', 'python3-yaml',
                'python3-matplotlib', 'python3-ruamel.yaml'}
# pip-only dependencies: package.xml names each in a comment
PIP_ONLY = ('rosbags', 'mcap', 'filterpy', 'numba', 'dask')
LAUNCH_FILES = ('device.launch.py', 'fleet.launch.py')
EXECUTABLES = ('mems_plant', 'mems_estimator', 'mems_controller', 'mems_recorder', 'mems_fleet',
               'mems')
COPY = ('package.xml', 'setup.py', 'setup.cfg', 'resource', 'config', 'launch', 'mems_sim',
        'mems_control')
# rosdep keys of the imported modules that have one (a ROS package's key is its name)
ROSDEP_KEYS = {'numpy': 'python3-numpy', 'scipy': 'python3-scipy', 'yaml': 'python3-yaml',
               'matplotlib': 'python3-matplotlib', 'ruamel': 'python3-ruamel.yaml',
               'pytest': 'python3-pytest', 'hypothesis': 'python3-hypothesis',
               'flake8': 'python3-flake8', 'pydocstyle': 'python3-pydocstyle'}
ROS_PACKAGES = {'rclpy', 'ament_index_python', 'builtin_interfaces', 'rcl_interfaces',
                'diagnostic_msgs', 'rosgraph_msgs', 'sensor_msgs', 'std_msgs', 'lifecycle_msgs',
                'launch', 'launch_ros'}
# imported, but not declared in package.xml, and why
UNDECLARED = {'rosbags': 'no rosdep key: pip (README)', 'mcap': 'no rosdep key: pip (README)',
              'filterpy': 'no rosdep key: pip (README)',
              'numba': 'optional: mems_sim.jit falls back to plain Python',
              'PIL': 'comes with python3-matplotlib',
              'pytest_timeout': 'optional: a timeout mark when installed',
              'dask': 'optional, no rosdep key: the Dask engine of mems sweep (pip)',
              'distributed': 'optional, no rosdep key: the Dask engine of mems sweep (pip)'}
# run by test/core/test_lint.py as `python -m TOOL`, not imported
LINTERS = ('flake8', 'pydocstyle')
LOCAL = {'mems_control', 'mems_sim'}      # and the modules under test/


# --------------------------------------------------------------------------------------------
# (a) metadata
# --------------------------------------------------------------------------------------------

def test_package_xml():
    root = ET.parse(os.path.join(REPO, 'package.xml')).getroot()
    assert root.tag == 'package' and root.get('format') == '3', root.attrib
    assert root.findtext('name') == PKG
    deps = {e.text.strip() for e in root.findall('exec_depend')}
    missing = EXEC_DEPENDS - deps
    assert not missing, f'package.xml lacks exec_depend {sorted(missing)}'
    assert root.findtext('export/build_type') == 'ament_python'
    for tag in ('version', 'description', 'maintainer', 'license'):
        assert (root.findtext(tag) or '').strip(), f'package.xml needs <{tag}>'


def test_package_xml_names_the_pip_only_dependencies_in_a_comment():
    text = pathlib.Path(REPO, 'package.xml').read_text(encoding='utf-8')
    comments = ' '.join(re.findall(r'<!--(.*?)-->', text, re.S))
    for name in PIP_ONLY:
        assert re.search(rf'\b{name}\b', comments), f'package.xml: no comment on {name}'
        assert name not in declared('exec_depend', 'depend', 'test_depend'), name


def setup_keyword(name):
    """Return the literal value of keyword `name` in setup.py's setup() call."""
    tree = ast.parse(pathlib.Path(REPO, 'setup.py').read_text(encoding='utf-8'))
    for node in ast.walk(tree):
        if isinstance(node, ast.keyword) and node.arg == name:
            return ast.literal_eval(node.value)
    raise AssertionError(f'setup.py has no {name}=')


def test_versions_agree():
    root = ET.parse(os.path.join(REPO, 'package.xml')).getroot()
    assert setup_keyword('version') == root.findtext('version').strip()
    assert setup_keyword('python_requires') == '>=3.11'
    # scripts/venv.sh accepts the Python versions of the Jazzy wheels: 3.11 to 3.13
    venv = pathlib.Path(REPO, 'scripts', 'venv.sh').read_text(encoding='utf-8')
    assert '(3, 11) <= sys.version_info[:2] <= (3, 13)' in venv


def test_pip_requirements_name_the_common_interfaces_meta_package():
    lines = pathlib.Path(REPO, 'requirements-ros.txt').read_text(encoding='utf-8').splitlines()
    reqs = {ln.split('#')[0].strip() for ln in lines} - {''}
    assert 'ros-jazzy-common-interfaces' in reqs and 'ros-jazzy-rclpy[fastrtps]' in reqs
    assert 'ros-jazzy-lifecycle-msgs' in reqs


def test_setup_installs_the_launch_files():
    files = dict(setup_keyword_data_files())
    assert sorted(os.path.basename(f) for f in files[f'share/{PKG}/launch']) == sorted(
        LAUNCH_FILES)


def setup_keyword_data_files():
    """Return setup.py's data_files with the globs expanded (in the repository)."""
    p = subprocess.run([sys.executable, '-c', (
        'import setuptools, json, runpy\n'
        'setuptools.setup = lambda **kw: print(json.dumps(kw["data_files"]))\n'
        'runpy.run_path("setup.py")')], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout)


def imported_modules(*folders):
    """Top-level names of the modules imported anywhere in `folders` (outside the stdlib)."""
    names = set()
    for folder in folders:
        for path in pathlib.Path(REPO, folder).rglob('*.py'):
            for node in ast.walk(ast.parse(path.read_text(encoding='utf-8'))):
                if isinstance(node, ast.Import):
                    names.update(a.name.split('.')[0] for a in node.names)
                elif isinstance(node, ast.ImportFrom) and node.level == 0:
                    names.add(node.module.split('.')[0])
    local = {p.stem for p in pathlib.Path(REPO, 'test').rglob('*.py')}
    return names - set(sys.stdlib_module_names) - LOCAL - local


def declared(*tags):
    """Return the keys of package.xml's dependency elements named `tags`."""
    root = ET.parse(os.path.join(REPO, 'package.xml')).getroot()
    return {e.text.strip() for tag in tags for e in root.findall(tag)}


def rosdep_key(module):
    """Return the rosdep key of a top-level module; None if it has none (UNDECLARED: why)."""
    if module in ROS_PACKAGES:
        return module
    if module in UNDECLARED:
        return None
    assert module in ROSDEP_KEYS, (f'{module} is imported: add its rosdep key to ROSDEP_KEYS '
                                   'or say in UNDECLARED why package.xml does not declare it')
    return ROSDEP_KEYS[module]


def test_package_xml_declares_what_the_package_imports():
    keys = {rosdep_key(m) for m in imported_modules('mems_control', 'mems_sim')} - {None}
    missing = keys - declared('exec_depend', 'depend')
    assert not missing, f'package.xml lacks exec_depend {sorted(missing)}'


def test_package_xml_declares_what_the_tests_import_and_run():
    keys = {rosdep_key(m) for m in (*imported_modules('test'), *LINTERS)} - {None}
    missing = keys - declared('test_depend', 'exec_depend', 'depend')
    assert not missing, f'package.xml lacks test_depend {sorted(missing)}'


def test_setup_cfg_and_resource_marker():
    cfg = configparser.ConfigParser(interpolation=None)
    assert cfg.read(os.path.join(REPO, 'setup.cfg'))
    assert cfg.get('develop', 'script_dir') == f'$base/lib/{PKG}'
    assert cfg.get('install', 'install_scripts') == f'$base/lib/{PKG}'
    assert os.path.isfile(os.path.join(REPO, 'resource', PKG)), 'resource/<pkg> marker'
    assert os.path.isfile(os.path.join(REPO, 'config', 'vdp_duffing.yaml'))


# --------------------------------------------------------------------------------------------
# (b) colcon build
# --------------------------------------------------------------------------------------------

def find_colcon():
    return shutil.which('colcon', path=os.path.dirname(sys.executable))


@pytest.fixture(scope='module')
def built(tmp_path_factory):
    colcon = find_colcon()
    if colcon is None:
        pytest.skip(f'colcon not installed beside {sys.executable} '
                    '(pip install colcon-common-extensions)')
    tmp = tmp_path_factory.mktemp('colcon')
    src = tmp / 'src' / PKG
    src.mkdir(parents=True)
    ignore = shutil.ignore_patterns('__pycache__', '*.pyc', '*.egg-info')
    for name in COPY:
        path = os.path.join(REPO, name)
        if os.path.isdir(path):
            shutil.copytree(path, src / name, ignore=ignore)
        else:
            shutil.copy2(path, src / name)
    env = dict(os.environ, COLCON_HOME=str(tmp / 'colcon_home'))
    cmd = [colcon, '--log-base', str(tmp / 'log'), 'build', '--base-paths', str(tmp / 'src'),
           '--build-base', str(tmp / 'build'), '--install-base', str(tmp / 'install')]
    p = subprocess.run(cmd, cwd=str(tmp), env=env, capture_output=True, text=True,
                       timeout=BUILD_TIMEOUT)
    assert p.returncode == 0, f'colcon build failed:\n{p.stdout}\n{p.stderr}'
    assert '1 package finished' in p.stdout, p.stdout
    return tmp / 'install' / PKG


@slow
def test_colcon_build_layout(built):
    lib = built / 'lib' / PKG
    for exe in EXECUTABLES:
        path = lib / exe
        assert path.is_file(), f'{path} missing; lib/{PKG} has {sorted(os.listdir(lib))}'
        assert os.access(path, os.X_OK), f'{path} not executable'
    marker = built / 'share' / 'ament_index' / 'resource_index' / 'packages' / PKG
    assert marker.is_file(), 'ament index marker missing: ros2 run would not find the package'
    assert (built / 'share' / PKG / 'config' / 'vdp_duffing.yaml').is_file()
    assert (built / 'share' / PKG / 'package.xml').is_file()
    for name in LAUNCH_FILES:
        assert (built / 'share' / PKG / 'launch' / name).is_file(), name
    sites = glob.glob(str(built / 'lib' / 'python3.*' / 'site-packages'))
    assert len(sites) == 1, sites
    for pkg in ('mems_sim', 'mems_control'):
        assert os.path.isfile(os.path.join(sites[0], pkg, '__init__.py')), pkg


def installed_env(built):
    """Return this process's environment (private domain), the install's site-packages."""
    site = glob.glob(str(built / 'lib' / 'python3.*' / 'site-packages'))[0]
    return dict(os.environ, PYTHONPATH=site), site


@slow
def test_built_plant_runs_from_install_and_stops_on_sigterm(built, tmp_path, ros_domain,
                                                            node_process, ros_args):
    env, site = installed_env(built)
    # the built copy, not the source tree, is what runs
    p = subprocess.run([sys.executable, '-c', 'import mems_sim; print(mems_sim.__file__)'],
                       cwd=str(tmp_path), env=env, capture_output=True, text=True, timeout=60)
    assert p.returncode == 0 and p.stdout.strip().startswith(site), (p.stdout, p.stderr)

    exe = str(built / 'lib' / PKG / 'mems_plant')
    proc = node_process('mems_plant', argv=[exe, *ros_args(remaps={'__node': 'plant_built'})],
                        env=env, cwd=str(tmp_path))
    try:
        # a fresh install compiles its numba kernels at the first start: ~15 s when idle
        up = wait_for_node('plant_built', proc, ros_domain, 180.0)
        assert proc.running, proc.describe()
        assert up, 'the built mems_plant never appeared on the ROS graph'
        proc.stop(signal.SIGTERM, timeout=15)
    finally:
        proc.close()
    proc.assert_clean_exit()


@slow
def test_mems_runs_from_the_install(built, tmp_path):
    # what `ros2 run mems_control mems report RUN` starts: lib/mems_control/mems
    env, _ = installed_env(built)
    exe = str(built / 'lib' / PKG / 'mems')
    p = subprocess.run([exe, '--help'], cwd=str(tmp_path), env=env, capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 0 and 'report' in p.stdout, (p.stdout, p.stderr)
    p = subprocess.run([exe, 'report', str(tmp_path / 'nothing')], cwd=str(tmp_path), env=env,
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and 'no such file' in p.stderr, (p.stdout, p.stderr)


@slow
def test_the_installed_launch_file_runs_the_installed_nodes(built, tmp_path, ros_domain,
                                                            monkeypatch):
    try:
        import launch
        from launch.actions import (IncludeLaunchDescription, OpaqueFunction,
                                    RegisterEventHandler, Shutdown, TimerAction)
        from launch.event_handlers import OnProcessExit
        from launch.launch_description_sources import PythonLaunchDescriptionSource
    except ImportError as exc:
        pytest.skip(f'the ROS 2 launch libraries cannot be imported ({exc})')
    env, site = installed_env(built)
    monkeypatch.setenv('PYTHONPATH', site)
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(built))
    monkeypatch.setenv('ROS_LOG_DIR', str(tmp_path / 'log'))
    codes, over, cmds = {}, [], []

    def on_exit(event, _context):
        codes[event.action.node_name] = event.returncode
        cmds.append(event.cmd[0])
    # runner:=auto finds lib/mems_control through the ament index: the colcon path
    description = launch.LaunchDescription([
        RegisterEventHandler(OnProcessExit(on_exit=on_exit)),
        IncludeLaunchDescription(PythonLaunchDescriptionSource(
            str(built / 'share' / PKG / 'launch' / 'device.launch.py')),
            launch_arguments={'namespace': 'built', 'duration': '0.5'}.items()),
        TimerAction(period=300.0, actions=[
            OpaqueFunction(function=lambda _context: over.append(True) or []),
            Shutdown(reason='wall limit')]),
    ])
    service = launch.LaunchService(argv=[])
    service.include_launch_description(description)
    assert service.run() == 0
    assert not over, f'wall limit: {codes}'
    assert codes == {f'/built/{n}': 0 for n in ('plant', 'estimator', 'controller')}
    assert sorted(cmds) == sorted(str(built / 'lib' / PKG / e) for e in
                                  ('mems_plant', 'mems_estimator', 'mems_controller'))


def wait_for_node(name, proc, domain, timeout):
    """Poll the ROS graph (private domain) until node `name` shows up or the process ends."""
    import rclpy
    import rclpy.context
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node('packaging_probe', context=ctx)
    try:
        end = time.monotonic() + timeout
        while time.monotonic() < end and proc.poll() is None:
            if name in [n for n, _ in node.get_node_names_and_namespaces()]:
                return True
            time.sleep(0.05)
        return False
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)
