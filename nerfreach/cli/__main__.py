"""``python -m nerfreach.cli``: the ``nerfreach`` command."""

import sys

from nerfreach.cli import main

sys.exit(main())
