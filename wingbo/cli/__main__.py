"""``python -m wingbo.cli ...`` = the ``wingbo`` command."""

import sys

try:
    from wingbo.cli.main import main
except KeyboardInterrupt:  # Ctrl-C while importing: one line, status 130
    print("wingbo: interrupted", file=sys.stderr)
    sys.exit(130)

sys.exit(main())
