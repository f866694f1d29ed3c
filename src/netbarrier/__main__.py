"""``python -m netbarrier``: the command line (:func:`netbarrier.interfaces.cli.main`)."""

import sys

from .interfaces.cli import main

sys.exit(main())
