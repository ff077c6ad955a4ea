"""``python -m jaxcvt`` runs the CLI."""

import sys

from jaxcvt.cli import main

sys.exit(main())
