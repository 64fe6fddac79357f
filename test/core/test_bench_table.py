"""The bench's targets section: a truth value prints as yes/no, a target met or NOT met."""
from mems_control.tools.bench.table import _target_lines


def test_target_values_print_yes_no():
    lines = _target_lines({'hosts_lockstep_equal': {'value': True, 'target': 'bit-identical',
                                                    'met': True},
                           'other_equal': {'value': False, 'target': 'bit-identical',
                                           'met': False},
                           'riccati_speedup': {'value': 3.14159, 'target': 2.0, 'met': True}})
    text = '\n'.join(lines)
    assert 'True' not in text and 'False' not in text
    equal, other, speed = lines[2:]
    assert equal.split()[:2] == ['hosts_lockstep_equal', 'yes'] and equal.endswith(' met')
    assert other.split()[:2] == ['other_equal', 'no'] and other.endswith('NOT met')
    assert speed.split()[:2] == ['riccati_speedup', '3.142']
