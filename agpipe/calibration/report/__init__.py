"""What calibration writes besides the robot parameters: the robot file's ``[calibration]``
table, ``REPORT/calibration.json`` and the Markdown report with its plots."""
