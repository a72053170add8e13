"""Robot controller service and its drivers (sim, xarm): to come with the robot issue."""
