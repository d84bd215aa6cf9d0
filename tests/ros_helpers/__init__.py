"""Helper scripts for tests that run ROS processes (run with sys.executable, never imported by the library)."""
