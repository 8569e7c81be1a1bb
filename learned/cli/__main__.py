"""``python -m learned.cli``: the `sofgan` command."""
import sys

from learned.cli import main

sys.exit(main())
