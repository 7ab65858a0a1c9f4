"""``python -m wearaid`` is the ``wearaid`` command."""

import sys

from wearaid.cli import main

sys.exit(main())
