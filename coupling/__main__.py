"""``python -m coupling`` is ``rainslide``."""

import sys

from .cli import main

sys.exit(main())
