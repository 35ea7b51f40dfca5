"""``python -m dgmp``: the command-line interface."""

from dgmp.cli import main

raise SystemExit(main())
