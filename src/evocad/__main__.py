"""``python -m evocad`` runs the command line (an interrupt while it starts is one line too)."""

import sys

try:
    from .app.cli import main
except KeyboardInterrupt:
    print("evocad: interrupted; nothing written", file=sys.stderr)
    sys.exit(130)

sys.exit(main())
