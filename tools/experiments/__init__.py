"""The paper's experiments: trials in parallel (trials), Sections 6.1-6.4 (experiments), the best static allocation
(allocation), t-tests (stats), the report (report) and the calibration of the task values (calibrate)."""
