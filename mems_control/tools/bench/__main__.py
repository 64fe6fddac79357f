"""`python -m mems_control.tools.bench`: the same as `mems bench`."""
import sys

from mems_control.tools.bench.cli import main

sys.exit(main())
