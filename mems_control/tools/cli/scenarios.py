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


WIDTH = 100     # characters of a description at most (a terminal's width when narrower)


def cut(text, width=WIDTH):
    """Return `text` within `width` characters, cut at a word with '…'."""
    if len(text) <= width:
        return text
    head = text[:max(width - 1, 0)]
    space = head.rfind(' ')
    if space > width // 2 and not text[width - 1].isspace():
        head = head[:space]                   # not inside a word
    return head.rstrip(' ,;:(-') + '…'


def cmd_scenarios(args=None):
    """Print the config folder and one line per scenario: its name and description.

    A description is its first sentence, cut at `WIDTH` characters (on a terminal at its
    width when narrower).
    """
    from mems_control.config.files import config_dir, scenario_names
    folder = config_dir()
    names = scenario_names()
    print(f'{folder}:')
    pad = max((len(n) for n in names), default=0)
    width = (min(WIDTH, max(20, shutil.get_terminal_size().columns - pad - 5))
             if sys.stdout.isatty() else WIDTH)
    for name in names:
        text = description(os.path.join(folder, f'{name}.yaml'))
        print(f'  {name:<{pad}}  {cut(text, width)}'.rstrip())
    return 0
