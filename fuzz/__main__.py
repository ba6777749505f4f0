"""``python -m fuzz --minutes 30``: see fuzz/run.py and docs/fuzzing.md."""

import sys

from .run import main

sys.exit(main())
