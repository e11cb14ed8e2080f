"""Deploy to the robot: serial protocol, board link, board emulator (and, later, the control loop)."""
