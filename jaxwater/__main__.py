"""``python -m jaxwater ...`` runs the ``jaxwater`` command line (`jaxwater.cli`)."""

import sys

from .cli import main

sys.exit(main())
