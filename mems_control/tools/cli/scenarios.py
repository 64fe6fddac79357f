"""`mems scenarios`: the scenarios in config/, each with the first sentence of its comment."""
import os
import re
import shutil
import sys

# a full stop after one of these does not end the sentence
ABBREVIATIONS = ('cf.', 'e.g.', 'i.e.', 'Fig.', 'Figs.', 'Eq.', 'Eqs.', 'vs.', 'approx.')
_END = re.compile(r'[.!?](?=\s|$)')


def first_sentence(text):
    """Return the first sentence of `text` (all of it without a sentence end)."""
    for end in _END.finditer(text):
        head = text[:end.end()]
        if not head.endswith(ABBREVIATIONS):
            return head
    return text


def description(path):
    """Return the first sentence of a YAML file's leading comment ('' without one)."""
    words = []
    try:
        with open(path, encoding='utf-8') as fh:
            for line in fh:
                text = line.strip()
                if not text.startswith('#'):
                    break
                words.append(text.lstrip('#').strip())
    except OSError:
        return ''
    return first_sentence(' '.join(w for w in words if w))


def cut(text, width):
    """Return `text` within `width` characters, cut with '…'."""
    return text if len(text) <= width else text[:max(width - 1, 0)].rstrip() + '…'


def cmd_scenarios(args=None):
    """Print the config folder and one line per scenario: its name and description.

    On a terminal the descriptions are cut to its width; piped, they are whole.
    """
    from mems_control.config.files import config_dir, scenario_names
    folder = config_dir()
    names = scenario_names()
    print(f'{folder}:')
    pad = max((len(n) for n in names), default=0)
    width = (max(20, shutil.get_terminal_size().columns - pad - 5)
             if sys.stdout.isatty() else None)
    for name in names:
        text = description(os.path.join(folder, f'{name}.yaml'))
        print(f'  {name:<{pad}}  {cut(text, width) if width else text}'.rstrip())
    return 0
