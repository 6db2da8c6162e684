"""``python -m adelta.cli``."""

import sys

from adelta.cli.main import main

sys.exit(main())
