"""``python -m khsim``: the same as the ``khsim`` command."""

import sys

from khsim.cli import main

sys.exit(main())
