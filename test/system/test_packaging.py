"""The ament_python layout: package.xml, setup.cfg and a real `colcon build`.

package.xml must declare what the package and its tests import; the installed `mems_plant` of
a built copy of the package must start and stop cleanly.

The build takes ~5–60 s; every subprocess here is bounded by a timeout, and the tests carry
a `timeout` mark when pytest-timeout is installed.
"""
import ast
import configparser
import glob
import os
import pathlib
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

EXEC_DEPENDS = {'rclpy', 'std_msgs', 'sensor_msgs', 'diagnostic_msgs', 'rosgraph_msgs',
                'rcl_interfaces', 'python3-numpy', 'python3-scipy'}
EXECUTABLES = ('mems_plant', 'mems_estimator', 'mems_controller', 'mems')
COPY = ('package.xml', 'setup.py', 'setup.cfg', 'resource', 'config', 'mems_sim',
        'mems_control')
# rosdep keys of the imported modules that have one (a ROS package's key is its name)
ROSDEP_KEYS = {'numpy': 'python3-numpy', 'scipy': 'python3-scipy', 'yaml': 'python3-yaml',
               'matplotlib': 'python3-matplotlib', 'ruamel': 'python3-ruamel.yaml',
               'pytest': 'python3-pytest', 'hypothesis': 'python3-hypothesis',
               'flake8': 'python3-flake8', 'pydocstyle': 'python3-pydocstyle'}
ROS_PACKAGES = {'rclpy', 'ament_index_python', 'builtin_interfaces', 'rcl_interfaces',
                'diagnostic_msgs', 'rosgraph_msgs', 'sensor_msgs', 'std_msgs'}
# imported, but not declared in package.xml, and why
UNDECLARED = {'rosbags': 'no rosdep key: pip (README)', 'mcap': 'no rosdep key: pip (README)',
              'filterpy': 'no rosdep key: pip (README)',
              'numba': 'optional: mems_sim.jit falls back to plain Python',
              'PIL': 'comes with python3-matplotlib',
              'pytest_timeout': 'optional: a timeout mark when installed'}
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
        up = wait_for_node('plant_built', proc, ros_domain, 30.0)
        assert proc.running, proc.describe()
        assert up, 'the built mems_plant never appeared on the ROS graph'
        proc.stop(signal.SIGTERM, timeout=15)
    finally:
        proc.close()
    proc.assert_clean_exit()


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
