"""``python -m snake_mj.cli``: the ``snake-mj`` executable."""

import sys

from snake_mj.cli import console_main

sys.exit(console_main())
