"""The built-in simulator: scenario files, the designed route, terrain and the robot plant."""
