"""`python -m agpf` runs the command line."""

import sys

from agpf.cli import main

sys.exit(main())
