"""``python -m coboguider.experiments.reaction_time``: the same as ``coboguider reaction-time``."""

import sys

from coboguider.experiments.reaction_time.cli import main

sys.exit(main())
