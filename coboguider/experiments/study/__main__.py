"""``python -m coboguider.experiments.study``: the same as ``coboguider study``."""

import sys

from coboguider.experiments.study.cli import main

sys.exit(main())
