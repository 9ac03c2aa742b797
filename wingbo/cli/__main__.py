"""``python -m wingbo.cli ...`` = the ``wingbo`` command."""

import sys

from wingbo.cli.main import main

sys.exit(main())
