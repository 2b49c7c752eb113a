"""Fixtures shared by several test modules (defined next to their helpers)."""

import os

from bracelets import bracelet, firmware_host  # noqa: F401 (the haptic tests' device fixtures)
from hypothesis import settings

# The property tests draw the same cases on every run (a CI run is a check, not a search: a case
# one run happens to find must not fail the next run at random). `explore` draws new cases each run:
# use it while developing, and add what it finds as an @example (docs/testing.md).
settings.register_profile("repeatable", derandomize=True, print_blob=True)
settings.register_profile("explore", derandomize=False, print_blob=True)
settings.load_profile(os.environ.get("COBOGUIDER_HYPOTHESIS_PROFILE", "repeatable"))
