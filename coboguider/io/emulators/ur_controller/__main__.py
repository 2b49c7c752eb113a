"""``python -m coboguider.io.emulators.ur_controller``: run one emulated controller."""

from coboguider.io.emulators.ur_controller import main

main()
