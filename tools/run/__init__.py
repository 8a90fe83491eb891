"""Running a simulation: the world, one process per robot and the recorder (spawn), the same cores in one process
(inproc), the per-run logins of `--secure` (security), and progress bars."""
