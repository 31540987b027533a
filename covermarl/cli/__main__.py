"""`python -m covermarl.cli ...`: the same as the `covermarl` script."""

import sys

from covermarl.cli import main

sys.exit(main())
