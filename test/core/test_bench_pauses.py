"""The bench's process pauser (`tools.bench.pauses`) on a child process."""
import subprocess
import sys
import time

import pytest

from mems_control.tools.bench.pauses import ProcessPauser, check_pause


def state(pid):
    """Return the process's state letter from /proc (T: stopped)."""
    with open(f'/proc/{pid}/stat', encoding='ascii') as fh:
        return fh.read().rsplit(')', 1)[1].split()[0]


def test_pauses_stop_and_resume_the_processes():
    child = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)'])
    try:
        pauser = ProcessPauser([child.pid], 0.05, 0.1).start()
        seen = set()
        end = time.monotonic() + 30.0       # a generous bound on seeing it stopped
        while 'T' not in seen and time.monotonic() < end:
            seen.add(state(child.pid))
            time.sleep(0.005)
        count = pauser.stop()
        assert 'T' in seen and count >= 1
        assert state(child.pid) != 'T'      # left running
        assert child.poll() is None
    finally:
        child.kill()
        child.wait()


def test_a_gone_process_is_no_error():
    """A pid past the kernel's largest (no such process, never another's) is skipped."""
    with open('/proc/sys/kernel/pid_max', encoding='ascii') as fh:
        gone = int(fh.read()) + 1
    pauser = ProcessPauser([gone], 0.01, 0.02).start()
    end = time.monotonic() + 30.0
    while pauser.count < 2 and time.monotonic() < end:
        time.sleep(0.01)
    assert pauser.stop() >= 2


@pytest.mark.parametrize('pause, every', [(0.0, 1.0), (1.0, 1.0), (2.0, 1.0), (-0.1, 1.0),
                                          (0.05, float('inf')), (float('nan'), 1.0)])
def test_a_pause_not_shorter_than_its_period_is_refused(pause, every):
    with pytest.raises(ValueError, match='shorter'):
        check_pause(pause, every)
