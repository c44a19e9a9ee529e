"""``python -m dynslam.cli``: the command line."""

import sys

from dynslam.cli import main

sys.exit(main())
