"""``python -m tiremu``."""

import sys

from tiremu.cli import main

sys.exit(main())
