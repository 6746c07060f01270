"""``python -m evocad`` runs the command line (an interrupt while it starts is one line too)."""

import sys
import warnings

# An interrupt that lands while Python reads a module's cached bytecode drops the open .pyc file before the
# handler below runs; with warnings enabled (PYTHONWARNINGS) that was a ResourceWarning line before our one
# line (seen once in tests/fuzz/test_fuzz_kill.py).  Only that case is silenced.
warnings.filterwarnings("ignore", message=r"unclosed file <_io\.\w+ name='.*\.pyc'>", category=ResourceWarning)

try:
    from .app.cli import main
except KeyboardInterrupt:
    print("evocad: interrupted; nothing written", file=sys.stderr)
    sys.exit(130)

sys.exit(main())
