"""`python -m pbfwindow.cli`: the same as the `pbfwindow` command."""

import sys

from .main import main

sys.exit(main())
