"""``python -m kinred_rs``: the ``kinred`` command."""

import sys

from .cli import main

sys.exit(main())
