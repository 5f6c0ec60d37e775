"""``python -m cofree.posttrain``: see `cofree.posttrain.cli`."""

from .cli import main

raise SystemExit(main())
