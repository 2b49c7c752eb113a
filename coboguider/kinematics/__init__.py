"""Robot kinematics (Pinocchio) and distance queries (coal)."""
