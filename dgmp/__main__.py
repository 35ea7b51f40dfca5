"""``python -m dgmp``: the command-line interface."""

from dgmp.study.cli import main

raise SystemExit(main())
