"""``python -m sonar_env.cli``: the ``sonar-env`` command without its console script."""

import sys

from sonar_env.cli.main import main

sys.exit(main())
