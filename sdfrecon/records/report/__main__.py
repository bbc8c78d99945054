"""``python -m sdfrecon.records.report <sweep dir> [...]``: see :mod:`sdfrecon.records.report.cli`."""
import sys

from sdfrecon.records.report.cli import main

sys.exit(main())
