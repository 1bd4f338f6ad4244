"""`python -m agpf.cli`: the same as the `agpf` console script."""

import sys

from agpf.cli import main

sys.exit(main())
