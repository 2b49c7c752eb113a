"""The paper's experiments, run on the monitor: the reaction-time protocol (:mod:`.reaction_time`)
and the collaborative-assembly study (:mod:`.study`)."""
