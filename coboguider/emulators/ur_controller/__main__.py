"""``python -m coboguider.emulators.ur_controller``: run one emulated controller."""

from coboguider.emulators.ur_controller import main

main()
