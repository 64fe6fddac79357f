"""The `mems` command line as a user meets it: refusals, help, version, scenarios, pipes.

Each refusal runs `python -m mems_control.tools.cli.main` in a subprocess: exit 2, one line
on stderr (`mems: error: ...`), no traceback. The kernels' modules are imported here first,
so the subprocesses find numba's cache warm (a cold one adds one 'compiling kernels' line).
"""
import os
import re
import subprocess
import sys

import pytest

import mems_control
from mems_control.tools.cli.scenarios import cut, description, first_sentence

CLI = [sys.executable, '-m', 'mems_control.tools.cli.main']
REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _cli(*args, cwd=None, timeout=300):
    return subprocess.run([*CLI, *args], capture_output=True, text=True, cwd=cwd,
                          timeout=timeout)


def _assert_refused(proc, words):
    lines = proc.stderr.splitlines()
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    assert 'Traceback' not in proc.stderr, proc.stderr
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith('mems: error: '), lines
    assert words in lines[0], lines


@pytest.mark.parametrize('args, words', [
    (['--set', 'controller.rho=abc'], 'rho must be a number'),
    (['--set', 'controller.nonexistent=1'], 'unknown parameter(s)'),
    (['--set', 'controller.Q=[1,2]'], 'Q must be'),
    (['--set', 'plant.dt=0'], 'dt must be > 0'),
    (['--set', 'controller.method=foo'], "controller method 'foo'"),
    (['--set', 'controller.rho=['], 'malformed value'),
    (['--duration', '-5'], '--duration must be > 0'),
    (['--duration', '-5', '--offline'], '--duration must be > 0'),
    (['--domain', '300'], '--domain must be'),
])
def test_refused_run_arguments_are_one_line_and_exit_2(tmp_path, args, words):
    proc = _cli('run', 'vdp_duffing', '--out', str(tmp_path / 'run'), *args, cwd=tmp_path)
    _assert_refused(proc, words)
    assert not (tmp_path / 'run').exists(), 'nothing is written for a refused run'


@pytest.mark.parametrize('scenario, args', [
    ('vdp_duffing', ['--set', 'controller.rho=abc']),
    ('vdp_duffing', ['--set', 'plant.dt=0']),
    ('vdp_duffing', ['--set', 'controller.nonexistent=1', '--offline']),
    ('vdp_duffing', ['--set', 'controller.Q=[1,2]']),                 # its size: the model's
    ('microactuator', ['--set', 'controller.Q2=[1,2]', '--offline']),
])
def test_a_refused_configuration_builds_nothing(tmp_path, scenario, args):
    """A value refused by the configuration check loads neither numba nor rclpy (fast)."""
    code = ('import runpy, sys\n'
            f'sys.argv = ["mems", "run", {scenario!r}, *{args!r}]\n'
            'try:\n'
            '    runpy.run_module("mems_control.tools.cli.main", run_name="__main__")\n'
            'except SystemExit as exc:\n'
            '    print(exc.code, "numba" in sys.modules, "rclpy" in sys.modules)\n')
    cold = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / 'empty_cache'))   # a fresh clone
    proc = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          cwd=tmp_path, timeout=300, env=cold)
    assert proc.stdout.split() == ['2', 'False', 'False'], proc.stdout + proc.stderr
    assert len(proc.stderr.splitlines()) == 1, proc.stderr      # no 'compiling kernels'


def test_refused_out_scenario_and_yaml(tmp_path):
    taken = tmp_path / 'a_file'
    taken.write_text('x')
    _assert_refused(_cli('run', 'vdp_duffing', '--offline', '--out', str(taken)),
                    'a file of that name exists')
    held = tmp_path / 'held'
    held.mkdir()
    (held / 'metrics.json').write_text('{}')
    _assert_refused(_cli('run', 'vdp_duffing', '--offline', '--out', str(held)),
                    'holds a run already')
    _assert_refused(_cli('run', 'no_such_scenario', '--offline', cwd=tmp_path),
                    "no scenario 'no_such_scenario'")
    bad = tmp_path / 'bad.yaml'
    bad.write_text('plant:\n  ros__parameters: [\n')
    _assert_refused(_cli('run', str(bad), '--offline', cwd=tmp_path), 'malformed YAML')
    assert sorted(p.name for p in tmp_path.iterdir()) == ['a_file', 'bad.yaml', 'held']


def test_no_arguments_print_the_help_and_exit_0():
    proc = _cli()
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith('usage: mems') and 'scenarios' in proc.stdout
    assert proc.stderr == ''


def test_version_is_the_package_version():
    with open(os.path.join(REPO, 'package.xml'), encoding='utf-8') as fh:
        xml = re.search(r'<version>([^<]+)</version>', fh.read()).group(1).strip()
    proc = _cli('--version')
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == f'mems {xml}' == f'mems {mems_control.__version__}'


def test_run_help_describes_the_executor_and_the_domain():
    out = _cli('run', '--help').stdout
    assert 'EventsExecutor' in out and 'SingleThreadedExecutor' in out
    assert '--domain' in out and 'private domain' in out


def test_scenarios_show_a_description_each():
    proc = _cli('scenarios')
    assert proc.returncode == 0, proc.stderr
    rows = proc.stdout.splitlines()[1:]
    assert len(rows) >= 10
    described = dict(row.strip().split(None, 1) for row in rows)
    assert described['vdp_duffing'].startswith('Coupled Van der Pol-Duffing MEMS')
    assert described['vdp_setpoint2'] == 'Setpoint 2 (cf. Fig. 6.12, 6.17b): constant x1_d = 0.5.'
    assert all(text.endswith(('.', ')', '…')) for text in described.values()), described
    # a long first sentence: its first 100 characters at most, cut at a word, with '…'
    assert max(len(text) for text in described.values()) <= 100, described
    chapter = described['microactuator_chapter']
    whole = description(os.path.join(REPO, 'config', 'microactuator_chapter.yaml'))
    assert len(whole) > 200 and chapter.endswith('…') and len(chapter) >= 80
    assert whole.startswith(chapter[:-1]) and whole[len(chapter) - 1] in ' ,', chapter


def test_first_sentence_skips_abbreviations(tmp_path):
    assert first_sentence('A (cf. Fig. 2). B.') == 'A (cf. Fig. 2).'
    assert first_sentence('no full stop') == 'no full stop'
    assert cut('short one.') == 'short one.' and cut('x' * 100) == 'x' * 100
    assert cut('alpha beta, gamma delta', 13) == 'alpha beta…'    # at a word, no comma
    assert cut('alpha beta gamma', 11) == 'alpha beta…'            # the word ends at the cut
    assert cut('x' * 150) == 'x' * 99 + '…'                        # no word to cut at
    path = tmp_path / 's.yaml'
    path.write_text('# First line goes\n# on here. Second.\nplant: {}\n# not this\n')
    assert description(str(path)) == 'First line goes on here.'
    path.write_text('plant: {}\n')
    assert description(str(path)) == ''


def test_a_closed_pipe_ends_the_listing_quietly():
    """`mems scenarios | head -1`: the reader is gone before mems writes; no BrokenPipeError."""
    read, write = os.pipe()
    proc = subprocess.Popen([*CLI, 'scenarios'], stdout=write, stderr=subprocess.PIPE,
                            text=True)
    os.close(write)
    os.close(read)              # the reader left before a line was written
    _, err = proc.communicate(timeout=120)
    assert 'BrokenPipeError' not in err and 'Traceback' not in err, err
    assert proc.returncode == 0, err


def test_a_doubtful_result_is_said_and_exits_1():
    """Infeasible ticks or rejected inputs: exit status 1, never a quiet 0."""
    from mems_control.tools.cli.run import doubts, exit_status
    clean = {'finite': True, 'infeasible_ticks': 0, 'rejected_inputs': 0}
    assert exit_status(clean) == 0 and doubts(clean) == []
    assert exit_status(dict(clean, infeasible_ticks=3)) == 1
    assert doubts(dict(clean, infeasible_ticks=3, rejected_inputs=2)) == [
        '3 infeasible ticks', '2 rejected inputs']
    assert exit_status(dict(clean, rejected_inputs=1)) == 1
    assert exit_status(dict(clean, finite=False)) == 1
    assert exit_status(dict(clean, stop_reason='interrupted', signal=2, rejected_inputs=1)) == 130


@pytest.mark.parametrize('scenario, sets, realtime, want', [
    ('vdp_duffing', [], False, 40.0 / 20),                          # 20 points over 40 τ
    ('vdp_duffing', ['controller.rho_min_period=5'], False, 5.0),   # the user's value kept
    ('vdp_duffing', [], True, 20.0),                                # realtime: the default
    ('microactuator', [], False, None),                             # no such parameter
    ('vdp_duffing', ['plant.duration=100000'], False, 3600.0),      # at most its bound
])
def test_a_lockstep_run_samples_rho_min_over_its_duration(scenario, sets, realtime, want):
    from mems_control.config.factories import loop_values
    from mems_control.tools.cli.run import _rho_min_in_simulated_time
    from mems_control.tools.session import prepare_params
    params = prepare_params(scenario, realtime=realtime, overrides=sets)
    _rho_min_in_simulated_time(params, loop_values(params))
    got = loop_values(params)['controller'].get('rho_min_period')     # as the node reads it
    assert got == want, got
