"""``python -m qlqg``: the ``qlqg`` command line."""
import sys

from qlqg.cli import main

sys.exit(main())
