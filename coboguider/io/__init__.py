"""Hardware links: robot (ur_rtde), mocap (UDP), haptics (serial), and recorded traces."""
