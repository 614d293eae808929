"""`python -m rig`: the `rig` command, as the console script runs it (rig.launch)."""

import sys

from .launch import main

sys.exit(main())
