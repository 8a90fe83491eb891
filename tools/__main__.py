"""`python -m tools` is `vchain`."""
import sys

from tools.cli import main

sys.exit(main())
