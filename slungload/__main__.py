"""``python -m slungload ...``: the console script ``slungload`` without its entry point."""

import sys

from slungload.cli import main

sys.exit(main())
