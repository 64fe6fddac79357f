#!/usr/bin/env python3
"""`mems bench` from a source checkout: python scripts/bench.py [--json FILE] [--quick] ..."""
import os
import sys

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from mems_control.tools.bench.cli import main  # noqa: E402

if __name__ == '__main__':
    sys.exit(main())
