"""``python -m sb3_difffp.cli``: the ``sb3-difffp`` command."""

import sys

from sb3_difffp.cli import main

sys.exit(main())
