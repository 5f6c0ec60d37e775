"""``python -m cofree.train``: see `cofree.train.cli`."""

from .cli import main

raise SystemExit(main())
